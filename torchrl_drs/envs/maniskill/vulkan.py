"""A Vulkan device for SAPIEN / ManiSkill3, including on machines without a GPU.

SAPIEN needs a Vulkan device even for state-only ManiSkill3 envs (building any
actor creates a render material). On a GPU-less Debian 12 machine,
``bash scripts/install_vulkan.sh`` installs a private Mesa 25 lavapipe (CPU Vulkan)
driver and its ICD file under :func:`default_icd_path`; :func:`ensure_vulkan_icd`
points the Vulkan loader at it, and :func:`check_vulkan` tells whether SAPIEN can
create a device, with the fix when it cannot.

Call :func:`ensure_vulkan_icd` before importing ``sapien`` or ``mani_skill``. The
Vulkan loader reads ``VK_ICD_FILENAMES`` when SAPIEN first creates its render
device, and a failed attempt is final for the process: SAPIEN does not retry.

Typical use, at the top of an entry point::

    from torchrl_drs.envs.maniskill.vulkan import check_vulkan, ensure_vulkan_icd

    ensure_vulkan_icd()  # before `import sapien` / `import mani_skill.envs`
    check_vulkan()  # optional: a clear error now rather than deep inside gym.make

Examples:
    >>> import os
    >>> from unittest import mock
    >>> from torchrl_drs.envs.maniskill.vulkan import ensure_vulkan_icd
    >>> with mock.patch.dict(os.environ):  # (restores the environment afterwards)
    ...     icd = ensure_vulkan_icd()
    ...     icd is None or os.environ.get("VK_ICD_FILENAMES", os.environ.get("VK_DRIVER_FILES")) == icd
    True
"""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys

__all__ = ["ICD_ENV_VARS", "check_vulkan", "default_icd_path", "ensure_vulkan_icd"]

#: The environment variables that select Vulkan drivers (ICD files); the second is
#: the newer loaders' name for the first.
ICD_ENV_VARS = ("VK_ICD_FILENAMES", "VK_DRIVER_FILES")

_INSTALL_COMMAND = "bash scripts/install_vulkan.sh"
_ICD_DIRS = ("/usr/share/vulkan/icd.d", "/etc/vulkan/icd.d", "/usr/local/share/vulkan/icd.d")
# The cheapest call that needs a Vulkan device: SAPIEN creates its render device
# lazily, on the first render object.
_PROBE = "import sapien; sapien.render.RenderMaterial()"
# Environment that decides which Vulkan loader and drivers SAPIEN gets.
_PROBE_ENV_VARS = (*ICD_ENV_VARS, "LD_LIBRARY_PATH", "SAPIEN_VULKAN_LIBRARY_PATH")
_check_cache: dict[tuple[str | None, ...], str | None] = {}


def default_icd_path() -> pathlib.Path:
    """The ICD file that ``scripts/install_vulkan.sh`` writes for its private lavapipe.

    ``$TORCHRL_DRS_VULKAN_DIR/lvp_icd.json``, by default
    ``${XDG_CACHE_HOME:-~/.cache}/torchrl_drs/vulkan/lvp_icd.json``: the same folder
    logic as the script. The file need not exist.

    Examples:
        >>> import os
        >>> from unittest import mock
        >>> default_icd_path().name
        'lvp_icd.json'
        >>> with mock.patch.dict(os.environ, {"TORCHRL_DRS_VULKAN_DIR": "/opt/vk"}):
        ...     default_icd_path().as_posix()
        '/opt/vk/lvp_icd.json'
    """
    folder = os.environ.get("TORCHRL_DRS_VULKAN_DIR")
    if not folder:
        cache = os.environ.get("XDG_CACHE_HOME") or pathlib.Path.home() / ".cache"
        folder = pathlib.Path(cache) / "torchrl_drs" / "vulkan"
    return pathlib.Path(folder) / "lvp_icd.json"


def _nvidia_present() -> bool:
    """Whether an NVIDIA Vulkan driver (ICD file) or kernel driver is on this machine."""
    for folder in _ICD_DIRS:
        if any(pathlib.Path(folder).glob("nvidia*.json")):
            return True
    # A GPU node whose driver ships no ICD file (SAPIEN then supplies its own): do not
    # switch it to CPU rendering, e.g. when a home folder is shared with CPU nodes.
    return os.path.exists("/proc/driver/nvidia/version")


def ensure_vulkan_icd() -> str | None:
    """Points the Vulkan loader at the private lavapipe driver, where that is the one to use.

    Call it before importing ``sapien`` or ``mani_skill`` (see the module docstring).

    - ``VK_ICD_FILENAMES`` or ``VK_DRIVER_FILES`` already set: left as they are, and
      that value is returned.
    - Else, when the ICD file at :func:`default_icd_path` exists and no NVIDIA driver
      is installed: ``os.environ["VK_ICD_FILENAMES"]`` is set to it, and it is
      returned.
    - Else ``None``: the loader uses the system's drivers.

    Returns:
        str | None: the ICD file(s) the loader will use, or ``None`` for the
        system's default.

    Examples:
        >>> import os
        >>> from unittest import mock
        >>> with mock.patch.dict(os.environ, {"VK_ICD_FILENAMES": "/opt/my_icd.json"}):
        ...     ensure_vulkan_icd()
        '/opt/my_icd.json'
        >>> with mock.patch.dict(os.environ, {"TORCHRL_DRS_VULKAN_DIR": "/nonexistent"}):
        ...     for var in ("VK_ICD_FILENAMES", "VK_DRIVER_FILES"):
        ...         _ = os.environ.pop(var, None)
        ...     print(ensure_vulkan_icd())
        None
    """
    for var in ICD_ENV_VARS:
        value = os.environ.get(var)
        if value:
            return value
    icd = default_icd_path()
    if icd.is_file() and not _nvidia_present():
        os.environ["VK_ICD_FILENAMES"] = str(icd)
        return str(icd)
    return None


def _fix_hint() -> str:
    """What to do about a failed check, given the environment and what is installed."""
    icd = default_icd_path()
    selected = {var: os.environ[var] for var in ICD_ENV_VARS if os.environ.get(var)}
    lines = []
    for var, value in selected.items():
        missing = [p for p in value.split(os.pathsep) if p and not os.path.exists(p)]
        if missing:
            lines.append(f"{var}={value} names missing file(s): {', '.join(missing)}.")
    if icd.is_file() and not _nvidia_present():
        if selected:
            lines.append(f"Fix: unset {' and '.join(selected)} or set VK_ICD_FILENAMES={icd}.")
        else:
            lines.append(
                f"Fix: the lavapipe ICD is installed ({icd}) but VK_ICD_FILENAMES is not "
                "set: call torchrl_drs.envs.maniskill.vulkan.ensure_vulkan_icd() before importing "
                f"sapien / mani_skill, or export VK_ICD_FILENAMES={icd}."
            )
        return "\n".join(lines)
    lines.append(
        "Fix: with a GPU, install its Vulkan driver (NVIDIA: the driver's Vulkan ICD, "
        f"nvidia_icd.json); without one (Debian 12), run `{_INSTALL_COMMAND}`, then call "
        "torchrl_drs.envs.maniskill.vulkan.ensure_vulkan_icd() before importing sapien / mani_skill "
        f"(it sets VK_ICD_FILENAMES={icd})."
    )
    return "\n".join(lines)


def _probe(timeout: float) -> str | None:
    """Runs the SAPIEN device check in a subprocess; returns the error message or None.

    The message does not include the fix (:func:`_fix_hint`), which is worked out when
    raising: it depends on more than the probe's environment.
    """
    try:
        proc = subprocess.run(
            [sys.executable, "-W", "ignore", "-c", _PROBE],
            capture_output=True,
            text=True,
            timeout=timeout,
            env=dict(os.environ),
        )
    except subprocess.TimeoutExpired:
        return f"SAPIEN did not create a Vulkan device within {timeout:g} s."
    if proc.returncode == 0:
        return None
    stderr = proc.stderr.strip()
    last = stderr.splitlines()[-1] if stderr else f"exit status {proc.returncode}"
    if "No module named 'sapien'" in stderr:
        return f"sapien is not installed in {sys.executable} ({last}): pip install mani-skill"
    if proc.returncode < 0:
        last = f"the check crashed with signal {-proc.returncode}; {last}"
    return (
        f"SAPIEN cannot create a Vulkan device ({last}). ManiSkill3 needs one even for "
        "state-only envs."
    )


def check_vulkan(timeout: float = 60.0) -> None:
    """Raises a clear error when SAPIEN cannot create a Vulkan device here.

    The check runs SAPIEN in a subprocess with this process's environment, so a
    failing or crashing driver cannot take this process down, and does not spoil it:
    SAPIEN never retries a failed device creation. The result is cached per process
    for each value of the Vulkan-related environment variables (its cost:
    ``docs/platform.md``). Call :func:`ensure_vulkan_icd` first.

    Args:
        timeout (float): seconds the check may take. Defaults to ``60.0``.

    Raises:
        RuntimeError: when SAPIEN cannot create a Vulkan device (or is not installed);
            the message names the fix (``bash scripts/install_vulkan.sh`` or a GPU
            driver).

    Examples:
        >>> import os
        >>> from unittest import mock
        >>> with mock.patch.dict(os.environ, {"VK_ICD_FILENAMES": "/nonexistent.json"}):
        ...     check_vulkan()  # doctest: +IGNORE_EXCEPTION_DETAIL
        Traceback (most recent call last):
        RuntimeError: SAPIEN cannot create a Vulkan device (...)
    """
    key = tuple(os.environ.get(var) for var in _PROBE_ENV_VARS)
    if key not in _check_cache:
        _check_cache[key] = _probe(timeout)
    error = _check_cache[key]
    if error is None:
        return
    if not error.startswith("sapien is not installed"):
        error += "\n" + _fix_hint()
    raise RuntimeError(error)
