#!/usr/bin/env bash
# Give SAPIEN / ManiSkill3 a Vulkan device on a GPU-less Debian 12 machine.
#
# SAPIEN needs a Vulkan device even for state-only envs. Debian 12's own lavapipe
# (Mesa 22.3.6) is rejected by SAPIEN; Mesa 25.0.7 lavapipe from bookworm-backports
# works. This script installs the main-archive libvulkan1 + mesa-vulkan-drivers
# (they bring the libraries the backports driver links against), downloads the
# backports mesa-vulkan-drivers with a private apt configuration (the system's apt
# sources are left alone), extracts it into a private folder and writes an ICD json
# there. Point VK_ICD_FILENAMES at it before importing sapien, or call
# torchrl_drs.envs.maniskill.vulkan.ensure_vulkan_icd(), which does so.
#
# Usage: bash scripts/install_vulkan.sh [PYTHON]
#   PYTHON (optional): an interpreter with sapien installed; used to check at the end
#   that SAPIEN can create a Vulkan device.
#
# Environment:
#   TORCHRL_DRS_VULKAN_DIR      target folder
#                               (default: ${XDG_CACHE_HOME:-$HOME/.cache}/torchrl_drs/vulkan)
#   TORCHRL_DRS_SKIP_VULKAN=1   do nothing
#   TORCHRL_DRS_FORCE_LAVAPIPE=1  install lavapipe even when a GPU driver is present
#   TORCHRL_DRS_LAVAPIPE_VERSION  backports mesa-vulkan-drivers version
#                               (default: 25.0.7-2~bpo12+1)
set -euo pipefail

log() { printf '[vulkan] %s\n' "$*"; }
die() {
    printf '[vulkan] ERROR: %s\n' "$*" >&2
    exit 1
}

PY="${1:-}"
MESA_VERSION="${TORCHRL_DRS_LAVAPIPE_VERSION:-25.0.7-2~bpo12+1}"
ICD_API_VERSION="1.4.305" # of 25.0.7; read from the package's own ICD file when there
DIR="${TORCHRL_DRS_VULKAN_DIR:-${XDG_CACHE_HOME:-$HOME/.cache}/torchrl_drs/vulkan}"
ICD="$DIR/lvp_icd.json"
LIB="$DIR/usr/lib/x86_64-linux-gnu/libvulkan_lvp.so"
KEYRING="/usr/share/keyrings/debian-archive-keyring.gpg"
SYSTEM_PKGS=(libvulkan1 mesa-vulkan-drivers)
SAPIEN_CHECK='import sapien; sapien.render.RenderMaterial()'

# verify ICD_FILE: run the SAPIEN check with PYTHON (when given); ICD_FILE may be
# empty (use the system's ICDs).
verify() {
    local icd="$1"
    [[ -n "$PY" ]] || return 0
    log "checking that SAPIEN can create a Vulkan device with $PY ..."
    local out rc=0
    if [[ -n "$icd" ]]; then
        out="$(VK_ICD_FILENAMES="$icd" "$PY" -W ignore -c "$SAPIEN_CHECK" 2>&1)" || rc=$?
    else
        out="$("$PY" -W ignore -c "$SAPIEN_CHECK" 2>&1)" || rc=$?
    fi
    if [[ $rc -eq 0 ]]; then
        log "OK: SAPIEN created a Vulkan device${icd:+ (VK_ICD_FILENAMES=$icd)}"
        return 0
    fi
    printf '%s\n' "$out" | tail -n 5 >&2
    die "SAPIEN could not create a Vulkan device (exit $rc)${icd:+ with VK_ICD_FILENAMES=$icd}"
}

# A usable private ICD: json + driver present and every library it links against found.
icd_usable() {
    [[ -f "$ICD" && -f "$LIB" ]] || return 1
    grep -qF "$LIB" "$ICD" || return 1
    # (no `ldd | grep -q`: with pipefail, grep's early exit can fail the pipeline)
    if command -v ldd >/dev/null 2>&1; then
        local libs
        libs="$(ldd "$LIB" 2>/dev/null || true)"
        [[ "$libs" != *"not found"* ]] || return 1
    fi
    return 0
}

gpu_driver_present() {
    if command -v nvidia-smi >/dev/null 2>&1 && nvidia-smi -L >/dev/null 2>&1; then
        return 0
    fi
    local d
    for d in /usr/share/vulkan/icd.d /etc/vulkan/icd.d /usr/local/share/vulkan/icd.d; do
        compgen -G "$d/nvidia*.json" >/dev/null && return 0
    done
    # NVIDIA kernel driver loaded (a driver install without nvidia-smi / ICD file)
    [[ -e /proc/driver/nvidia/version ]]
}

pkg_installed() {
    [[ "$(dpkg-query -W -f='${Status}' "$1" 2>/dev/null || true)" == "install ok installed" ]]
}

# ---------------------------------------------------------------- fast paths
if [[ "${TORCHRL_DRS_SKIP_VULKAN:-0}" == "1" ]]; then
    log "TORCHRL_DRS_SKIP_VULKAN=1: skipping"
    exit 0
fi

if icd_usable; then
    log "lavapipe ICD already installed: $ICD"
    verify "$ICD"
    exit 0
fi

if [[ "${TORCHRL_DRS_FORCE_LAVAPIPE:-0}" != "1" ]] && gpu_driver_present; then
    log "GPU Vulkan driver present (NVIDIA): lavapipe not needed (TORCHRL_DRS_FORCE_LAVAPIPE=1 to install anyway)"
    verify ""
    exit 0
fi

# ---------------------------------------------------------------- platform
ARCH="$(uname -m)"
OS_ID="" OS_VERSION_ID=""
if [[ -r /etc/os-release ]]; then
    # shellcheck disable=SC1091
    OS_ID="$(. /etc/os-release && echo "${ID:-}")"
    # shellcheck disable=SC1091
    OS_VERSION_ID="$(. /etc/os-release && echo "${VERSION_ID:-}")"
fi
if [[ "$ARCH" != "x86_64" || "$OS_ID" != "debian" || "$OS_VERSION_ID" != "12" ]]; then
    cat >&2 <<EOF
[vulkan] This script only handles Debian 12 (bookworm) on x86_64; found ${OS_ID:-unknown} ${OS_VERSION_ID:-?} on $ARCH.
[vulkan] SAPIEN needs a Vulkan 1.2+ device with descriptorBindingPartiallyBound. Install instead:
[vulkan]   - with a GPU: the vendor's driver (NVIDIA: the proprietary driver incl. its Vulkan ICD), or
[vulkan]   - without a GPU: the Vulkan loader and a recent Mesa lavapipe (CPU Vulkan) from your
[vulkan]     distribution (Debian/Ubuntu: libvulkan1 mesa-vulkan-drivers; Fedora: vulkan-loader
[vulkan]     mesa-vulkan-drivers); Mesa 22.3 is too old for SAPIEN, Mesa 25.0 works,
[vulkan]     then check: python -c "import sapien; sapien.render.RenderMaterial()"
EOF
    exit 1
fi

command -v dpkg-deb >/dev/null 2>&1 || die "dpkg-deb not found"
command -v apt-get >/dev/null 2>&1 || die "apt-get not found"

# ---------------------------------------------------------------- system packages
missing=()
for p in "${SYSTEM_PKGS[@]}"; do
    pkg_installed "$p" || missing+=("$p")
done
if ((${#missing[@]})); then
    if [[ "$(id -u)" -ne 0 ]]; then
        cat >&2 <<EOF
[vulkan] ERROR: missing system packages: ${missing[*]} (root needed). Run:
  sudo apt-get update
  sudo DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends ${missing[*]}
  bash $0${PY:+ $PY}
EOF
        exit 1
    fi
    export DEBIAN_FRONTEND=noninteractive
    need_update=0
    for p in "${missing[@]}"; do
        policy="$(apt-cache policy "$p" 2>/dev/null || true)"
        [[ "$policy" =~ Candidate:\ [^\(] ]] || need_update=1
    done
    if ((need_update)); then
        log "apt-get update"
        apt-get update -qq
    fi
    log "apt-get install ${missing[*]}"
    if ! apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null; then
        # stale package lists (404s): refresh once and retry
        log "install failed; apt-get update and retry"
        apt-get update -qq
        apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
    fi
fi

# ---------------------------------------------------------------- private backports download
mkdir -p "$DIR"
if command -v flock >/dev/null 2>&1; then
    exec 9>"$DIR/.lock"
    flock 9
    if icd_usable; then # another run finished while we waited
        log "lavapipe ICD installed by a concurrent run: $ICD"
        verify "$ICD"
        exit 0
    fi
fi

# The machine's Debian mirror: first URI of a deb822 stanza serving suite bookworm.
find_mirror() {
    local f
    for f in /etc/apt/sources.list.d/*.sources; do
        [[ -r "$f" ]] || continue
        awk '
            function flush() {
                if (uri != "" && suites ~ /(^| )bookworm( |$)/ && types ~ /(^| )deb( |$)/) { print uri; found = 1; exit }
                uri = ""; suites = ""; types = ""
            }
            /^[[:space:]]*#/ { next }
            /^[[:space:]]*$/ { flush(); next }
            tolower($1) == "uris:" { uri = $2 }
            tolower($1) == "suites:" { $1 = ""; suites = $0 " " }
            tolower($1) == "types:" { $1 = ""; types = $0 " " }
            END { if (!found) flush() }
        ' "$f"
    done | head -n 1
}
MIRROR="$(find_mirror || true)"
MIRRORS=()
[[ -n "$MIRROR" ]] && MIRRORS+=("${MIRROR%/}")
[[ "${MIRROR%/}" != "http://deb.debian.org/debian" ]] && MIRRORS+=("http://deb.debian.org/debian")

APT_DIR="$DIR/apt"
DEB_DIR="$DIR/debs"
mkdir -p "$APT_DIR/lists/partial" "$APT_DIR/cache/archives/partial" "$DEB_DIR"
SANDBOX=()
# as root apt downloads as user _apt, which cannot reach a folder under /root: download as
# root (what apt falls back to anyway, with a warning); files are still hash-checked.
[[ "$(id -u)" -eq 0 ]] && SANDBOX=(-o APT::Sandbox::User=root)

APT_OPTS=(
    "${SANDBOX[@]}"
    -o Dir::Etc::SourceList="$APT_DIR/sources.list"
    -o Dir::Etc::SourceParts=/dev/null
    -o Dir::Etc::Preferences=/dev/null
    -o Dir::Etc::PreferencesParts=/dev/null
    -o Dir::State::Lists="$APT_DIR/lists"
    -o Dir::Cache="$APT_DIR/cache"
)
private_apt() { apt-get -q "${APT_OPTS[@]}" "$@"; }

# a .deb kept from an earlier run (apt %-escapes ':' in file names; match any version)
DEB="$(find "$DEB_DIR" -maxdepth 1 -name 'mesa-vulkan-drivers_*_amd64.deb' -print -quit)"
if [[ -n "$DEB" ]] && [[ "$(dpkg-deb -f "$DEB" Version 2>/dev/null)" != "$MESA_VERSION" ]]; then
    rm -f "$DEB"
    DEB=""
fi
if [[ -z "$DEB" ]]; then
    for uri in "${MIRRORS[@]}"; do
        log "downloading mesa-vulkan-drivers=$MESA_VERSION from $uri bookworm-backports (private apt config)"
        printf 'deb [signed-by=%s] %s bookworm-backports main\n' "$KEYRING" "$uri" >"$APT_DIR/sources.list"
        if ! private_apt update -qq >/dev/null; then
            log "apt-get update failed for $uri"
            continue
        fi
        if (cd "$DEB_DIR" && private_apt download -qq "mesa-vulkan-drivers:amd64=$MESA_VERSION" >/dev/null); then
            DEB="$(find "$DEB_DIR" -maxdepth 1 -name 'mesa-vulkan-drivers_*_amd64.deb' -print -quit)"
            [[ -n "$DEB" ]] && break
        fi
        log "download failed from $uri; versions there: $(apt-cache "${APT_OPTS[@]}" madison mesa-vulkan-drivers 2>/dev/null | awk -F'|' '{gsub(/ /,"",$2); printf "%s ", $2}')"
    done
    [[ -n "$DEB" ]] || die "could not download mesa-vulkan-drivers=$MESA_VERSION (set TORCHRL_DRS_LAVAPIPE_VERSION to a version bookworm-backports has)"
fi

log "extracting $(basename "$DEB") into $DIR"
dpkg-deb -x "$DEB" "$DIR"
[[ -f "$LIB" ]] || die "$LIB missing after extraction"
if command -v ldd >/dev/null 2>&1; then
    missing_libs="$(ldd "$LIB" 2>&1 | grep 'not found' || true)"
    [[ -z "$missing_libs" ]] || die "$LIB links against missing libraries: $missing_libs"
fi

pkg_icd="$DIR/usr/share/vulkan/icd.d/lvp_icd.json"
if [[ -f "$pkg_icd" ]]; then
    v="$(sed -n 's/.*"api_version"[[:space:]]*:[[:space:]]*"\([0-9.]*\)".*/\1/p' "$pkg_icd" | head -n 1)"
    [[ -n "$v" ]] && ICD_API_VERSION="$v"
fi
tmp="$(mktemp "$DIR/.lvp_icd.json.XXXXXX")"
printf '{"ICD": {"api_version": "%s", "library_path": "%s"}, "file_format_version": "1.0.0"}\n' \
    "$ICD_API_VERSION" "$LIB" >"$tmp"
chmod 644 "$tmp"
mv -f "$tmp" "$ICD"
log "wrote $ICD"

verify "$ICD"
log "done: export VK_ICD_FILENAMES=$ICD (or call torchrl_drs.envs.maniskill.vulkan.ensure_vulkan_icd() before importing sapien)"
