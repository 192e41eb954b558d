#!/usr/bin/env bash
# The GPU check: one command, from the repository root, on a machine with an NVIDIA GPU.
# About 7-8 minutes on one H100 (an estimate) once the venv exists (the first set-up
# downloads a CUDA torch and the pinned packages: add their time). Not yet run on a GPU
# by this project.
#
#   bash scripts/gpu_check.sh
#
# Without a usable NVIDIA GPU (no nvidia-smi, or it fails) it prints one line and exits 0.
# Otherwise: bash scripts/setup.sh (.venv; it skips lavapipe when an NVIDIA driver is
# present; where SAPIEN then finds no Vulkan device, e.g. a container without the driver's
# Vulkan libraries, the CPU Vulkan driver instead: physics stays on CUDA), a CUDA build of
# the pinned torch when the venv's has none, then these steps,
# each with a header line, its own time limit and its log, one failing step not stopping
# the others, and a summary table at the end (exit status 1 if any step failed):
#
#   a. gpu-tests   pytest -m gpu tests/test_gpu.py: exact terminal states vs ManiSkill's
#                  ManiSkillVectorEnv, partial resets of every ManiSkill family, learn +
#                  resume on cuda
#   b. env-1024,   env-steps/s of ManiSkillEnv vs raw ManiSkill (ManiSkillVectorEnv, the
#      env-4096    same actions) on PickCube-v1, GPU simulation (goal: >= 0.95x raw)
#   c. sac-update  SAC updates/s, ours vs a hand-written CleanRL-style update, on CUDA,
#                  batch 1024, 3x256 (goal: >= 1.0x)
#   d. demos,      20 scripted PickCube demos (drs-demos, CPU simulator), then a DrS
#      learn       learning run on task=pick_cube with 256 GPU envs for a time budget
#                  (stopped by SIGTERM, which the trainer checkpoints); prints its success
#                  curve (the eval rows of metrics.csv)
#
# Logs: outputs/gpu_check/<date-time>/ (one per step, and the learning run's folder).
# Environment: GPU_CHECK_PYTHON=<python> uses that interpreter as it is (no set-up, no
# torch install; it needs the project installed, pip install -e .); TORCH_CUDA_INDEX (default https://download.pytorch.org/whl/cu126);
# GPU_CHECK_LEARN_SECONDS (default 150); GPU_CHECK_OUT (the log folder).
set -uo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.." || exit 1

# The learning run's algo.* overrides, in one place (the algo group's keys may be
# regrouped): 256 GPU envs, one batched step per training round, 32 SAC updates per round.
ALGO_OVERRIDES="algo.collector.num_envs=256 algo.collector.train_every=256 algo.utd=0.125 algo.collector.learning_starts=5120"

if ! command -v nvidia-smi >/dev/null 2>&1 || ! nvidia-smi -L >/dev/null 2>&1; then
    echo "[gpu-check] no usable NVIDIA GPU here (nvidia-smi is missing or fails): nothing to check."
    exit 0
fi

say() { echo "[gpu-check] $*"; }
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1} PYTHONUNBUFFERED=1
OUTDIR=${GPU_CHECK_OUT:-outputs/gpu_check/$(date +%Y-%m-%d_%H-%M-%S)}
mkdir -p "$OUTDIR"
say "$(nvidia-smi -L | head -n 1); logs in $OUTDIR"
T_START=$SECONDS

# ------------------------------------------------------------------ set-up
if [[ -n "${GPU_CHECK_PYTHON:-}" ]]; then
    PY=$GPU_CHECK_PYTHON
    say "GPU_CHECK_PYTHON=$PY: no set-up, its packages as they are"
else
    PY=.venv/bin/python
    say "set-up: bash scripts/setup.sh"
    if ! bash scripts/setup.sh; then
        if [[ -x "$PY" ]] && "$PY" -c 'import sapien' >/dev/null 2>&1; then
            say "bash scripts/setup.sh failed (see above), but $PY has SAPIEN: going on" \
                "(its last step checks the Vulkan device, which is looked at again below)"
        else
            say "FAILED: bash scripts/setup.sh (see above); nothing checked."
            exit 1
        fi
    fi
fi

# SAPIEN needs a Vulkan device even for state-only ManiSkill. A container given the NVIDIA
# driver's compute libraries but not its Vulkan ones has none: then use the CPU Vulkan
# driver (lavapipe; it only has to exist, the physics stays on CUDA), which
# ensure_vulkan_icd() does not pick by itself where an NVIDIA driver is present.
vulkan_ok() { "$PY" -W ignore -c 'import sapien; sapien.render.RenderMaterial()' >/dev/null 2>&1; }
if ! "$PY" -c 'import sapien, mani_skill, torchrl_drs' >/dev/null 2>&1; then
    say "FAILED: $PY cannot import sapien, mani_skill and torchrl_drs (GPU_CHECK_PYTHON needs"         "the project installed: pip install -e .); nothing checked."
    exit 1
fi
if ! vulkan_ok; then
    LVP_ICD="${TORCHRL_DRS_VULKAN_DIR:-${XDG_CACHE_HOME:-$HOME/.cache}/torchrl_drs/vulkan}/lvp_icd.json"
    say "SAPIEN cannot create a Vulkan device with the NVIDIA driver: using the CPU Vulkan" \
        "driver instead (TORCHRL_DRS_FORCE_LAVAPIPE=1 bash scripts/install_vulkan.sh)"
    if [[ ! -f "$LVP_ICD" ]] && ! TORCHRL_DRS_FORCE_LAVAPIPE=1 bash scripts/install_vulkan.sh "$PY"; then
        say "FAILED: no Vulkan device for SAPIEN (see above); nothing checked."
        exit 1
    fi
    export VK_ICD_FILENAMES=$LVP_ICD
    if ! vulkan_ok; then
        say "FAILED: SAPIEN cannot create a Vulkan device, with VK_ICD_FILENAMES=$LVP_ICD either."
        exit 1
    fi
    say "VK_ICD_FILENAMES=$LVP_ICD (software Vulkan; the simulation runs on the GPU)"
fi

# a CUDA build of the pinned torch, where the venv's has none
if [[ -z "${GPU_CHECK_PYTHON:-}" ]] &&
    ! "$PY" -c 'import sys, torch; sys.exit(0 if torch.version.cuda else 1)'; then
    installed=$("$PY" -c 'import torch; print(torch.__version__)')
    pin=$(sed -n 's/^[[:space:]]*"torch==\([^"]*\)".*/\1/p' pyproject.toml | head -n 1)
    version=${pin:-${installed%%+*}}
    index=${TORCH_CUDA_INDEX:-https://download.pytorch.org/whl/cu126}
    tag=${index##*/}
    say "the venv's torch $installed has no CUDA: installing torch==$version+$tag from $index" \
        "into $PY's venv (pyproject pins torch==${pin:-?}; a multi-GB download)"
    if ! "$PY" -m pip install "torch==$version+$tag" --index-url "$index"; then
        say "no torch==$version+$tag there: reinstalling torch==$version from pip's default" \
            "index (whose Linux x86_64 build is the CUDA one); or set TORCH_CUDA_INDEX"
        "$PY" -m pip install --force-reinstall --no-deps "torch==$version" &&
            "$PY" -m pip install "torch==$version"
    fi
fi
if ! "$PY" -c 'import sys, torch; sys.exit(0 if torch.cuda.is_available() else 1)'; then
    say "FAILED: $PY's torch ($("$PY" -c 'import torch; print(torch.__version__)' 2>&1)) sees no" \
        "CUDA device although nvidia-smi does; nothing checked."
    exit 1
fi
say "$("$PY" -c 'import torch; print(f"torch {torch.__version__}, CUDA {torch.version.cuda}, {torch.cuda.get_device_name()}")')"
say "set-up done in $((SECONDS - T_START)) s"

# ------------------------------------------------------------------ steps
NAMES=() RESULTS=() TIMES=() NOTES=()

# step NAME LIMIT_S CMD...: runs CMD under a time limit (SIGTERM, then SIGKILL 30 s later),
# its output shown and kept in $OUTDIR/NAME.log; records PASS / FAIL / TIMEOUT and the
# benchmark verdict lines ("  -> ...") for the summary.
step() {
    local name=$1 limit=$2
    shift 2
    local log="$OUTDIR/$name.log" t0=$SECONDS rc
    echo
    echo "=== [$name] (limit ${limit} s) $*"
    timeout --kill-after=30 "$limit" "$@" 2>&1 | tee "$log"
    rc=${PIPESTATUS[0]}
    # the benchmarks' verdict lines, else the log's last line (pytest's count, drs-demos' total)
    local note
    note=$(grep -E '^ *-> ' "$log" | sed 's/^ *-> //' | paste -sd ';' -)
    [[ -n "$note" ]] || note=$(grep -v '^[[:space:]]*$' "$log" | tail -n 1)
    record "$name" "$rc" "$((SECONDS - t0))" "$note"
}

record() { # NAME RC SECONDS NOTE
    local result
    case $2 in
        0) result=PASS ;;
        124 | 137) result=TIMEOUT ;;
        *) result="FAIL($2)" ;;
    esac
    NAMES+=("$1") RESULTS+=("$result") TIMES+=("$3") NOTES+=("${4:0:160}")
    echo "=== [$1] $result in $3 s"
}

# the drs-<name> console script next to $PY, else the same function through $PY
cli() {
    local exe
    exe="$(dirname "$PY")/drs-$1"
    if [[ -x "$exe" ]]; then
        CLI=("$exe")
    else
        CLI=("$PY" -c "from torchrl_drs.cli import $1; $1()")
    fi
}

# a. the GPU-marked tests (a skip here means a test did not run: a failure of the check)
step gpu-tests 300 "$PY" -m pytest -m gpu -q tests/test_gpu.py
if [[ "${RESULTS[-1]}" == PASS && "${NOTES[-1]}" == *skipped* ]]; then
    RESULTS[-1]="FAIL(skip)"
fi

# b. env-steps/s, adapter vs raw ManiSkill, GPU simulation
for n in 1024 4096; do
    step "env-$n" 240 "$PY" benchmarks/bench_maniskill_env.py --sim-backend physx_cuda \
        --num-envs "$n" --rounds 10 --steps 50
done

# c. SAC updates/s on CUDA at the paper's sizes
step sac-update 150 "$PY" benchmarks/bench_sac_update.py --device cuda --batch-size 1024 \
    --hidden 256 --depth 3

# d. scripted demos (CPU simulator), then a DrS learning run on the GPU for a time budget
cli demos
step demos 180 "${CLI[@]}" pick_cube --num 20 --out demos/pick_cube.h5

LEARN_SECONDS=${GPU_CHECK_LEARN_SECONDS:-150}
LEARN_DIR="$OUTDIR/learn"
cli learn
# shellcheck disable=SC2206  # ALGO_OVERRIDES is a space-separated list of overrides
# (total_steps is beyond what the budget reaches; it also sizes the replay buffer)
LEARN=("${CLI[@]}" task=pick_cube reward=drs device=cuda total_steps=1000000
    demos=demos/pick_cube.h5 log_every=2560 eval.every=10240 eval.episodes=16 eval.num_envs=16
    checkpoint.every=1000000 "hydra.run.dir=$LEARN_DIR" $ALGO_OVERRIDES)
echo
echo "=== [learn] (time budget ${LEARN_SECONDS} s, then SIGTERM) ${LEARN[*]}"
t0=$SECONDS
if [[ -f demos/pick_cube.h5 ]]; then
    timeout --preserve-status --kill-after=60 "$LEARN_SECONDS" "${LEARN[@]}" 2>&1 | tee "$OUTDIR/learn.log"
    rc=${PIPESTATUS[0]}
    note=$(grep -E '^\[drs\] (done|stopped by SIGTERM)' "$OUTDIR/learn.log" | tail -n 1)
    # the success curve: the eval rows of metrics.csv
    "$PY" - "$LEARN_DIR/metrics.csv" <<'EOF' | tee -a "$OUTDIR/learn.log"
import csv, sys
try:
    rows = list(csv.DictReader(open(sys.argv[1])))
except FileNotFoundError:
    sys.exit(f"no {sys.argv[1]}: the run logged nothing")
rate = {int(float(r["step"])): r.get("time/env_steps_per_s") for r in rows if r.get("time/env_steps_per_s")}
cols = ["eval/success_rate", "eval/reach_grasped", "eval/reach_placed", "eval/return"]
print("success curve (eval rows of metrics.csv):")
print(f"  {'step':>9}  {'success':>7}  {'grasped':>7}  {'placed':>7}  {'return':>7}  {'env steps/s':>11}")
n = 0
for r in rows:
    if r.get("eval/success_rate"):
        n += 1
        step = int(float(r["step"]))
        v = [float(r.get(c) or "nan") for c in cols]
        print(f"  {step:>9}  {v[0]:7.2f}  {v[1]:7.2f}  {v[2]:7.2f}  {v[3]:7.2f}  {float(rate.get(step) or 'nan'):11.0f}")
print(f"  ({n} evaluations)")
sys.exit(0 if n else 1)
EOF
    curve_rc=${PIPESTATUS[0]}
    ((rc == 0 && curve_rc != 0)) && rc=1
else
    echo "no demos/pick_cube.h5 (the demos step failed): skipped"
    rc=1 note="skipped: no demos"
fi
record learn "$rc" "$((SECONDS - t0))" "$note"

# ------------------------------------------------------------------ summary
echo
echo "=== GPU check summary ($(nvidia-smi -L | head -n 1 | sed 's/ (UUID.*//'), $((SECONDS - T_START)) s in all; logs in $OUTDIR)"
printf '  %-11s %-9s %6s  %s\n' step result seconds "verdict / note"
failed=0
for i in "${!NAMES[@]}"; do
    printf '  %-11s %-9s %6s  %s\n' "${NAMES[$i]}" "${RESULTS[$i]}" "${TIMES[$i]}" "${NOTES[$i]}"
    [[ "${RESULTS[$i]}" == PASS ]] || failed=1
done
exit "$failed"
