"""ManiSkill3 as a batched TorchRL environment, with exact terminal states.

torchrl has no ManiSkill3 wrapper, and its ``GymWrapper`` silently replaces the
terminal observation of a ManiSkill vector env by the reset one (it reads
``final_obs`` where ManiSkill writes ``final_observation``). DrS routes every
trajectory by its final state, so :class:`ManiSkillEnv` drives ManiSkill itself:

- ManiSkill's own auto-reset is never used. ``gym.make`` of a ManiSkill 3.0.1 env
  returns ``TimeLimitWrapper(OrderEnforcing(env))`` with no auto-reset (only
  ``ManiSkillVectorEnv``, which ``gym.make_vec`` adds, auto-resets). A step
  returns the simulator's true next state; torchrl then calls :meth:`_reset` with
  the ``"_reset"`` mask of the done envs (``env.rollout``,
  ``step_and_maybe_reset``, collectors), and ManiSkill resets that subset
  (``reset(options={"env_idx": ...})`` on the GPU, the sub-env itself on the CPU).
  So ``("next", "observation")`` at a done step is the real final observation and
  the following root ``"observation"`` is the reset one; the same holds for every
  ``info`` entry.
- GPU simulation (``physx_cuda``): one ManiSkill env with ``num_envs`` parallel
  scenes; tensors stay on its device. CPU simulation (``physx_cpu``): ManiSkill
  allows one scene per env, so ``num_envs`` CPU envs are stepped in turn in this
  process (faster than worker processes on a small machine: ``benchmarks/README.md``).
"""

from __future__ import annotations

import contextlib
import difflib
import os
import traceback
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data.tensor_specs import Bounded, Categorical, Composite, TensorSpec, Unbounded
from torchrl.envs import EnvBase

from torchrl_drs.envs.maniskill.video import VIDEO_FORMATS, EpisodeVideoWriter

__all__ = ["MissingAssetError", "ManiSkillEnv", "REWARD_MODES", "SIM_BACKENDS"]

#: The reward modes ManiSkill3 knows (``"sparse"`` is returned as float here).
REWARD_MODES: tuple[str, ...] = ("sparse", "dense", "normalized_dense", "none")
#: Accepted ``sim_backend`` values (``"physx_cuda:N"`` selects GPU ``N``).
SIM_BACKENDS: tuple[str, ...] = ("auto", "physx_cpu", "cpu", "physx_cuda", "cuda", "gpu")
_CPU_NAMES = ("physx_cpu", "cpu")
# Observation modes that need no renderer.
_STATE_OBS_MODES = ("state", "state_dict", "none")
# Keys of the step output that an info entry may not shadow.
_RESERVED = ("observation", "reward", "done", "terminated", "truncated", "action", "next")
# Reset-only info entries that are not part of the state.
_RESET_ONLY_INFO = ("reconfigure",)


class MissingAssetError(FileNotFoundError):
    """A ManiSkill3 task's asset data (YCB, PartNet-Mobility, ...) is not downloaded.

    Raised by :class:`ManiSkillEnv` before the env is built, and instead of
    ManiSkill's interactive download prompt (which would block on stdin). The
    message names the ``python -m mani_skill.utils.download_asset <env_id>`` command.

    Examples:
        >>> issubclass(MissingAssetError, FileNotFoundError)
        True
    """


def _download_command(env_id: str) -> str:
    return f"python -m mani_skill.utils.download_asset {env_id}"


def _import_maniskill() -> None:
    """Imports ManiSkill (registering its envs) and our task modules, after setting up Vulkan.

    Every public module of :mod:`torchrl_drs.envs.maniskill.tasks` is imported, so the
    envs they register (``PickSingleObject-v1``, ...) are known to ``gym.make``; adding
    a family module there needs no change here.
    """
    import importlib
    import pkgutil

    from torchrl_drs.envs.maniskill import tasks
    from torchrl_drs.envs.maniskill.vulkan import ensure_vulkan_icd

    ensure_vulkan_icd()  # before SAPIEN creates its render device
    import mani_skill.envs  # noqa: F401  (registers the envs)

    for info in pkgutil.iter_modules(tasks.__path__):
        if not info.name.startswith("_"):
            importlib.import_module(f"{tasks.__name__}.{info.name}")


def _resolve_sim_backend(
    sim_backend: str, num_envs: int, device: torch.device | str | None = None
) -> tuple[str, bool]:
    """Returns (ManiSkill sim_backend string, is_gpu).

    ``"auto"`` follows ``device`` when one is given (``cuda[:N]`` -> ``physx_cuda[:N]``,
    ``cpu`` -> ``physx_cpu``); without one it picks the GPU when ``num_envs > 1`` and
    CUDA is available.
    """
    if not isinstance(sim_backend, str):
        raise TypeError(f"sim_backend must be a string, got {type(sim_backend).__name__}.")
    name = sim_backend.split(":", 1)[0]
    if name not in SIM_BACKENDS:
        raise ValueError(
            f"Unknown sim_backend {sim_backend!r}; expected one of {list(SIM_BACKENDS)} "
            "(or 'physx_cuda:N' for GPU N)."
        )
    if name == "auto":
        if device is not None:
            device = torch.device(device)
            if device.type == "cuda":
                index = "" if device.index is None else f":{device.index}"
                return f"physx_cuda{index}", True
            return "physx_cpu", False
        gpu = num_envs > 1 and torch.cuda.is_available()
        return ("physx_cuda" if gpu else "physx_cpu"), gpu
    if name in _CPU_NAMES:
        if ":" in sim_backend:
            raise ValueError(f"sim_backend {sim_backend!r}: the CPU backend takes no device index.")
        return "physx_cpu", False
    index = sim_backend.split(":", 1)[1] if ":" in sim_backend else None
    return ("physx_cuda" if index is None else f"physx_cuda:{index}"), True


def _check_env_id(env_id: str) -> Any:
    """Returns ManiSkill's registry entry of ``env_id``, or raises a clear error."""
    from mani_skill.utils.registration import REGISTERED_ENVS

    if not isinstance(env_id, str):
        raise TypeError(f"env_id must be a string, got {type(env_id).__name__}.")
    if env_id in REGISTERED_ENVS:
        return REGISTERED_ENVS[env_id]
    close = difflib.get_close_matches(env_id, list(REGISTERED_ENVS), n=3, cutoff=0.5)
    hint = f" Did you mean {', '.join(map(repr, close))}?" if close else ""
    import gymnasium as gym

    if env_id in gym.registry:
        hint += (
            f" {env_id!r} is a gymnasium env but not a ManiSkill3 one: use "
            "torchrl.envs.GymEnv for it."
        )
    raise ValueError(
        f"Unknown ManiSkill3 env id {env_id!r}.{hint} Fix: use one of the ids in "
        "mani_skill.utils.registration.REGISTERED_ENVS (e.g. 'PickCube-v1'), or register "
        "your own task with @mani_skill.utils.registration.register_env before creating it."
    )


def _missing_assets(env_id: str, env_spec: Any) -> list[str]:
    """The data sources ``env_id`` needs that are not downloaded (ManiSkill's own check)."""
    from mani_skill.utils import assets

    missing = []
    for asset_id in env_spec.asset_download_ids or []:
        if asset_id in assets.DATA_GROUPS:
            ids = assets.expand_data_group_into_individual_data_source_ids(asset_id)
        else:
            ids = [asset_id]
        missing += [i for i in ids if not assets.is_data_source_downloaded(i)]
    return missing


def _asset_error(env_id: str, what: str) -> MissingAssetError:
    return MissingAssetError(
        f"ManiSkill3 env {env_id!r} needs asset data that is not on this machine ({what}). "
        f"Fix: download it once with `{_download_command(env_id)}` (needs network; set "
        "MS_ASSET_DIR to choose where ManiSkill keeps its data), then retry."
    )


@contextlib.contextmanager
def _no_download_prompt(env_id: str) -> Iterator[None]:
    """Turns ManiSkill's interactive asset-download prompt (``input()``) into an error."""
    from mani_skill.utils import download_asset

    original = download_asset.prompt_yes_no

    def refuse(message: str) -> bool:
        raise _asset_error(env_id, message.strip())

    download_asset.prompt_yes_no = refuse
    try:
        yield
    finally:
        download_asset.prompt_yes_no = original


def _is_vulkan_error(err: BaseException) -> bool:
    text = str(err)
    return any(
        s in text
        for s in ("failed to find a rendering device", "vk::", "Vulkan", "ErrorIncompatibleDriver")
    )


def _vulkan_error(err: BaseException) -> RuntimeError:
    from torchrl_drs.envs.maniskill.vulkan import check_vulkan

    try:
        check_vulkan()
    except RuntimeError as checked:
        return RuntimeError(f"No usable Vulkan device for ManiSkill3/SAPIEN: {checked}")
    return RuntimeError(
        f"SAPIEN could not create its Vulkan device ({err}), although a fresh process can. "
        "Fix: call torchrl_drs.envs.maniskill.vulkan.ensure_vulkan_icd() before anything imports "
        "sapien / mani_skill, or export VK_ICD_FILENAMES (on a GPU-less machine run "
        "`bash scripts/install_vulkan.sh`)."
    )


def _make_one(env_id: str, control_mode: str | None, kwargs: dict[str, Any]) -> Any:
    """``gym.make`` with ManiSkill's failure modes turned into clear errors."""
    import gymnasium as gym

    try:
        with _no_download_prompt(env_id):
            return gym.make(env_id, control_mode=control_mode, **kwargs)
    except AssertionError as err:
        if control_mode is not None and "supported modes" in str(err):
            raise ValueError(
                f"control_mode {control_mode!r} is not a control mode of the robot of "
                f"{env_id!r} ({err}). Fix: pass one of those modes, or control_mode=None "
                "for the task's default."
            ) from None
        raise
    except RuntimeError as err:
        if _is_vulkan_error(err):
            raise _vulkan_error(err) from err
        raise


def _leaves(obs: Any, prefix: tuple[str, ...] = ("observation",)) -> dict[NestedKey, torch.Tensor]:
    """Flattens a ManiSkill observation (tensor or nested dict) to {nested key: tensor}."""
    if isinstance(obs, torch.Tensor):
        return {prefix if len(prefix) > 1 else prefix[0]: obs}
    if isinstance(obs, Mapping):
        out: dict[NestedKey, torch.Tensor] = {}
        for k, v in obs.items():
            out.update(_leaves(v, (*prefix, str(k))))
        return out
    raise TypeError(f"unsupported ManiSkill observation leaf of type {type(obs).__name__}.")


def _spec_of(value: torch.Tensor, batch: int, device: torch.device) -> TensorSpec:
    shape = (batch, *value.shape[1:])
    if value.dtype == torch.bool:
        return Categorical(2, shape=shape, dtype=torch.bool, device=device)
    if value.dtype == torch.uint8:
        return Bounded(0, 255, shape=shape, dtype=torch.uint8, device=device)
    return Unbounded(shape=shape, dtype=value.dtype, device=device)


@dataclass
class _SubEnv:
    """One ManiSkill env (``n`` scenes) holding rows ``start:start + n`` of the batch."""

    env: Any  # gym.make's TimeLimitWrapper(OrderEnforcing(BaseEnv))
    start: int
    n: int
    last: dict[NestedKey, torch.Tensor] = field(default_factory=dict)
    rows: slice = field(init=False)

    def __post_init__(self) -> None:
        self.rows = slice(self.start, self.start + self.n)

    @property
    def base(self) -> Any:
        return self.env.unwrapped


def _closer() -> str | None:
    """The innermost caller outside torchrl's env classes and this module (who closed the env)."""
    here = Path(__file__).resolve()
    for frame in reversed(traceback.extract_stack()[:-2]):
        path = Path(frame.filename)
        if path.resolve() != here and "torchrl/envs" not in path.as_posix():
            return f"{'/'.join(path.parts[-2:])}:{frame.lineno} ({frame.name})"
    return None


class ManiSkillEnv(EnvBase):
    """A ManiSkill3 task as a TorchRL env of batch size ``[num_envs]``, CPU or GPU simulation.

    **Output.** ``"observation"`` (float32 ``[num_envs, obs_dim]`` for
    ``obs_mode="state"``; a nested entry for dict observation modes), every entry of
    the task's ``info`` (``success``, ``fail``, ``is_grasped``, ``elapsed_steps``, ...,
    shapes as ManiSkill gives them, usually ``[num_envs]``; also in the reset output,
    so stage indicators can read them at reset), ``"reward"`` float32
    ``[num_envs, 1]`` (``"sparse"``: ManiSkill's bool success as 0/1 float, minus
    ``fail`` where the task has it; ``"dense"`` / ``"normalized_dense"`` as
    ManiSkill computes them), and ``"terminated"`` (success or fail, ManiSkill's own),
    ``"truncated"`` (the time limit, ``elapsed_steps >= max_episode_steps``, per env)
    and ``"done"`` (either), bool ``[num_envs, 1]``.

    **Terminal states.** ManiSkill's auto-reset is not used: at a done step
    ``("next", ...)`` holds the simulator's real final observation and info; torchrl
    (``rollout``, ``step_and_maybe_reset``, collectors) then resets the done envs
    through the ``"_reset"`` mask, so the next root ``"observation"`` is the reset one.

    **Batching.** GPU simulation (``physx_cuda``): one ManiSkill env with
    ``num_envs`` parallel scenes; outputs stay on its CUDA device unless ``device``
    says otherwise. CPU simulation (``physx_cpu``): ManiSkill allows one scene per env,
    so ``num_envs`` independent CPU envs are stepped in turn, in this process (a Python
    loop over envs is unavoidable there). ``sim_backend="auto"`` follows ``device``
    (``cuda`` -> ``physx_cuda``, ``cpu`` -> ``physx_cpu``); with ``device=None`` it picks
    the GPU when ``num_envs > 1`` and CUDA is available, else the CPU. In-process stepping is the
    only CPU mode; for worker processes, wrap ``ManiSkillEnv(num_envs=1)`` factories in
    :class:`~torchrl.envs.ParallelEnv` yourself. Measured throughput, against raw
    ManiSkill and against worker processes: ``benchmarks/README.md``.

    **Seeding.** ``seed`` (or :meth:`set_seed`) makes episodes reproducible. Env ``i``
    of the batch has its own seed stream: its first episode after seeding uses
    ManiSkill seed ``seed + i`` (the same episode as ``gym.make(env_id).reset(seed=
    seed + i)`` on the CPU), its later episodes seeds drawn from
    ``numpy.random.default_rng([seed, i])``. :attr:`episode_seeds` tells the seed of
    each env's current episode. On the GPU, a partial reset (some scenes only) draws
    every reset scene's initial state from one torch stream seeded by the first reset
    env's seed: that env's entry is that seed, the others' are ``-1`` (no single
    ManiSkill seed reproduces them). ``seed=None`` draws the seed from torch's global
    generator.

    **Model variety.** Tasks with a model set (objects, faucets, cabinets) draw one
    model per scene at each reconfiguration (ManiSkill's per-scene
    ``_batched_episode_rng`` choice). CPU envs reconfigure on their own resets with
    ManiSkill's ``reconfiguration_freq``. A GPU env cannot reconfigure on a partial
    reset, so with ``reconfiguration_freq=0`` each scene would keep its first model for
    the whole run; ``reconfigure_every=N`` ends every episode (``truncated``) after
    ``N`` batch steps, and torchrl's full reset that follows draws new models for all
    scenes. :meth:`request_reconfigure` asks for it at the next full reset (evaluation
    does, every round, on envs that do not reconfigure themselves). :attr:`model_ids`
    says which model each scene simulates.

    **Video.** ``record_video=<folder>`` renders env 0 after every reset and step
    (ManiSkill's ``render_rgb_array``; on a machine without a GPU this is software
    Vulkan and slow, see ``docs/platform.md``) and writes one ``episode_NNNN.mp4`` (or
    ``.gif``) per finished episode; :meth:`close` writes an unfinished one. Meant for
    evaluation envs. The camera is the task's human-render camera (set its size with
    ``human_render_camera_configs=dict(width=..., height=...)``).

    Args:
        env_id (str): a ManiSkill3 env id, e.g. ``"PickCube-v1"``.
        num_envs (int): batch size. Defaults to ``1``.

    Keyword Args:
        sim_backend (str): ``"auto"``, ``"physx_cpu"`` or ``"physx_cuda"`` (or
            ``"physx_cuda:N"``). Defaults to ``"auto"``.
        control_mode (str, optional): the robot's control mode; ``None`` for the task's
            default.
        obs_mode (str): ManiSkill observation mode. Defaults to ``"state"``.
        reward_mode (str): one of :data:`REWARD_MODES`. Defaults to ``"sparse"``.
        device (torch.device, optional): the device of the outputs, and of the
            simulation when ``sim_backend="auto"``; defaults to the simulation's device.
        seed (int, optional): seed of the episode streams (see above).
        record_video (str or PathLike, optional): folder for env 0's episode videos.
        video_format (str): ``"mp4"`` or ``"gif"``. Defaults to ``"mp4"``.
        video_fps (float, optional): defaults to the task's control frequency.
        reconfigure_every (int): every this many batch steps, every env's episode is
            truncated and the full reset that follows loads new models (see "Model
            variety"). ``0`` (default): never.
        **env_kwargs: passed to ``gymnasium.make`` (so to ManiSkill), e.g.
            ``max_episode_steps``, ``robot_uids``, ``sim_config``,
            ``reconfiguration_freq``, ``render_backend``,
            ``human_render_camera_configs``.

    Raises:
        ValueError: unknown env id; a control mode the robot does not have; an option
            combination that cannot work (GPU simulation with ``num_envs > 1`` and
            ``reconfiguration_freq != 0``: partial resets cannot reconfigure, use
            the CPU backend; ``render_mode="human"`` with several CPU envs).
        RuntimeError: no Vulkan device (names ``scripts/install_vulkan.sh``); GPU
            simulation requested without CUDA.
        MissingAssetError: (a ``FileNotFoundError``) the task's asset data is not downloaded (names the
            ``python -m mani_skill.utils.download_asset <env_id>`` command; never
            prompts on stdin).

    Examples:
        >>> from torchrl.envs.utils import check_env_specs
        >>> env = ManiSkillEnv("PickCube-v1", num_envs=2, seed=0, max_episode_steps=4)
        >>> check_env_specs(env)
        >>> data = env.rollout(6, break_when_any_done=False)
        >>> data["next", "observation"].shape, data["next", "is_grasped"].dtype
        (torch.Size([2, 6, 42]), torch.bool)
        >>> data["next", "truncated"][0, :, 0].tolist()  # time limit at step 4
        [False, False, False, True, False, False]
        >>> data["elapsed_steps"][0].tolist()  # the root after the done step is the reset one
        [0, 1, 2, 3, 0, 1]
        >>> _ = env.set_seed(3)
        >>> _ = env.reset()
        >>> env.episode_seeds.tolist()  # env i's first episode after seeding: seed + i
        [3, 4]
        >>> env.close()
    """

    def __init__(
        self,
        env_id: str,
        num_envs: int = 1,
        *,
        sim_backend: str = "auto",
        control_mode: str | None = None,
        obs_mode: str = "state",
        reward_mode: str = "sparse",
        device: torch.device | str | None = None,
        seed: int | None = None,
        record_video: str | os.PathLike | None = None,
        video_format: str = "mp4",
        video_fps: float | None = None,
        reconfigure_every: int = 0,
        **env_kwargs: Any,
    ) -> None:
        # --- argument checks that need no simulator (cheap, before any import) ---
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be an int >= 1, got {num_envs!r}.")
        if reward_mode not in REWARD_MODES:
            raise ValueError(
                f"reward_mode must be one of {list(REWARD_MODES)}, got {reward_mode!r}."
            )
        if (
            isinstance(reconfigure_every, bool)
            or not isinstance(reconfigure_every, int)
            or (reconfigure_every < 0)
        ):
            raise ValueError(
                f"reconfigure_every must be an int >= 0 (batch steps between forced "
                f"reconfigurations; 0: never), got {reconfigure_every!r}."
            )
        if video_format not in VIDEO_FORMATS:
            raise ValueError(
                f"video_format must be one of {list(VIDEO_FORMATS)}, got {video_format!r}."
            )
        backend, gpu = _resolve_sim_backend(sim_backend, num_envs, device)
        if gpu and num_envs > 1 and env_kwargs.get("reconfiguration_freq"):
            raise ValueError(
                f"reconfiguration_freq={env_kwargs['reconfiguration_freq']} cannot work with "
                f"GPU simulation and num_envs={num_envs}: the batch resets done envs "
                "separately, and ManiSkill cannot reconfigure on a partial reset. Fix: use "
                "sim_backend='physx_cpu' (each CPU env reconfigures on its own) or "
                "reconfiguration_freq=0."
            )
        if not gpu and num_envs > 1 and env_kwargs.get("render_mode") == "human":
            raise ValueError(
                f"render_mode='human' with num_envs={num_envs} CPU envs would open one viewer "
                "per env. Fix: num_envs=1 for the viewer, or record_video=<folder> to watch "
                "env 0."
            )
        if gpu and not torch.cuda.is_available():
            raise RuntimeError(
                f"sim_backend={sim_backend!r} needs CUDA (ManiSkill's GPU simulation), but "
                "torch sees no CUDA device here. Fix: sim_backend='physx_cpu' (or 'auto'), "
                f"which batches {num_envs} CPU envs behind the same interface."
            )

        # --- ManiSkill ---
        _import_maniskill()
        env_spec = _check_env_id(env_id)
        missing = _missing_assets(env_id, env_spec)
        if missing:
            shown = ", ".join(missing[:5]) + (
                f" and {len(missing) - 5} more" if len(missing) > 5 else ""
            )
            raise _asset_error(env_id, f"missing: {shown}")

        needs_render = record_video is not None or obs_mode not in _STATE_OBS_MODES
        user_render_backend = env_kwargs.pop("render_backend", None)
        render_backend = user_render_backend
        if render_backend is None:
            render_backend = ("gpu" if gpu else "cpu") if needs_render else "none"
        if gpu:
            index = backend.split(":", 1)[1] if ":" in backend else None
            sim_device = torch.device("cuda" if index is None else f"cuda:{index}")
        else:
            sim_device = torch.device("cpu")
        super().__init__(device=device if device is not None else sim_device, batch_size=[num_envs])
        self.env_id = env_id
        self.sim_backend = backend
        self.obs_mode = obs_mode
        self.reward_mode = reward_mode
        self.num_envs = num_envs
        self._gpu = gpu
        self._video: EpisodeVideoWriter | None = None
        self._subs: list[_SubEnv] = []
        self.reconfigure_every = reconfigure_every
        self._steps_since_reconfigure = 0
        self._reconfigure_next = False

        kwargs = dict(obs_mode=obs_mode, reward_mode=reward_mode, sim_backend=backend, **env_kwargs)
        subs = self._subs
        try:
            if gpu:
                kw = dict(kwargs, num_envs=num_envs, render_backend=render_backend)
                if record_video is not None and kw.get("render_mode") is None:
                    kw["render_mode"] = "rgb_array"
                subs.append(_SubEnv(_make_one(env_id, control_mode, kw), 0, num_envs))
            else:
                for i in range(num_envs):
                    kw = dict(kwargs, num_envs=1, render_backend=render_backend)
                    if i > 0 and user_render_backend is None and obs_mode in _STATE_OBS_MODES:
                        kw["render_backend"] = "none"  # only env 0 renders the video
                    if i == 0 and record_video is not None and kw.get("render_mode") is None:
                        kw["render_mode"] = "rgb_array"
                    subs.append(_SubEnv(_make_one(env_id, control_mode, kw), i, 1))
            self._setup(subs)
        except BaseException:
            self.close()
            raise
        base = subs[0].base

        # --- seeds and video ---
        self._episode_seeds = torch.full((num_envs,), -1, dtype=torch.int64)
        self._seed_rngs: list[np.random.Generator] = []
        self._fresh_seed: list[bool] = []
        self._seed: int | None = None
        if seed is None:
            seed = int(torch.randint(0, 2**31 - num_envs, ()).item())
        self.set_seed(seed)
        if record_video is not None:
            fps = video_fps if video_fps is not None else float(base.control_freq)
            self._video = EpisodeVideoWriter(Path(record_video), video_format, fps)
        self.is_closed = False

    def _setup(self, subs: list[_SubEnv]) -> None:
        """Devices and specs, from a reset of every sub-env (ManiSkill's own fixed seeds)."""
        num_envs, env_id = self.num_envs, self.env_id
        base = subs[0].base
        self.control_mode: str = base.control_mode
        self.max_episode_steps: int | None = getattr(subs[0].env, "_max_episode_steps", None)
        sim_device = torch.device(base.device)
        if sim_device.type == "cuda" and sim_device.index is None:
            sim_device = torch.device("cuda", torch.cuda.current_device())
        self._sim_device = sim_device
        self._to_out = self.device != sim_device

        for sub in subs:
            obs, info = sub.env.reset()
            sub.last = self._state_of(obs, info, keys=None)
            for k, v in sub.last.items():
                if v.ndim == 0 or v.shape[0] != sub.n:
                    raise ValueError(
                        f"{env_id!r}: output entry {k!r} has shape {tuple(v.shape)}, not batched "
                        f"over the env's {sub.n} scene(s); ManiSkillEnv cannot batch it."
                    )
        first = subs[0].last
        self._info_keys: list[str] = [k for k in first if not self._is_obs_key(k)]
        self._state_keys: list[NestedKey] = list(first)
        self._flat_keys = all(isinstance(k, str) for k in first)
        for k in self._info_keys:
            if k in _RESERVED:
                raise ValueError(
                    f"{env_id!r} reports an info entry {k!r}, which clashes with a TorchRL key."
                )
        obs_specs = {k: _spec_of(v, num_envs, self.device) for k, v in first.items()}
        observation_spec = Composite(shape=(num_envs,), device=self.device)
        for k, spec in obs_specs.items():
            observation_spec[k] = spec
        self.observation_spec = observation_spec
        space = base.single_action_space
        if not hasattr(space, "low"):
            raise ValueError(
                f"{env_id!r} with control_mode={self.control_mode!r} has a non-Box action space "
                f"({space}); ManiSkillEnv supports Box action spaces only."
            )
        low = torch.as_tensor(np.asarray(space.low), dtype=torch.float32)
        high = torch.as_tensor(np.asarray(space.high), dtype=torch.float32)
        self.action_spec = Bounded(
            low=low.expand(num_envs, *low.shape),
            high=high.expand(num_envs, *high.shape),
            shape=(num_envs, *low.shape),
            dtype=torch.float32,
            device=self.device,
        )
        self.reward_spec = Unbounded(shape=(num_envs, 1), dtype=torch.float32, device=self.device)
        self.done_spec = Composite(
            done=Categorical(2, shape=(num_envs, 1), dtype=torch.bool, device=self.device),
            terminated=Categorical(2, shape=(num_envs, 1), dtype=torch.bool, device=self.device),
            truncated=Categorical(2, shape=(num_envs, 1), dtype=torch.bool, device=self.device),
            shape=(num_envs,),
            device=self.device,
        )

    # ------------------------------------------------------------------ helpers
    @staticmethod
    def _is_obs_key(key: NestedKey) -> bool:
        return key == "observation" or (isinstance(key, tuple) and key[0] == "observation")

    def _state_of(
        self, obs: Any, info: Mapping[str, Any], keys: list[NestedKey] | None
    ) -> dict[NestedKey, torch.Tensor]:
        """Observation + info of one sub-env as {key: tensor [n, ...]} (ManiSkill's tensors).

        With ``keys`` (the spec'd entries), the output has exactly those; ``None`` (at
        construction) takes every tensor entry. The tensors may be ManiSkill's own
        buffers: :meth:`_gather` copies them.
        """
        if keys is None:
            state = _leaves(obs)
            for k, v in info.items():
                if k not in _RESET_ONLY_INFO and isinstance(v, torch.Tensor):
                    state[k] = v
            return state
        state = {"observation": obs} if isinstance(obs, torch.Tensor) else _leaves(obs)
        try:
            for k in self._info_keys:
                state[k] = info[k]
        except KeyError:
            missing = [k for k in self._info_keys if k not in info]
            raise KeyError(
                f"{self.env_id}: ManiSkill's info lacks {missing}, which its first reset had."
            ) from None
        return state

    def _gather(
        self, per_sub: list[dict[NestedKey, torch.Tensor]]
    ) -> dict[NestedKey, torch.Tensor]:
        """Concatenates the sub-envs' entries into fresh ``[num_envs, ...]`` tensors.

        Always copies: ManiSkill reuses buffers (on the CPU, ``info["elapsed_steps"]`` is
        the env's own counter, zeroed in place by its next reset).
        """
        if len(per_sub) == 1:
            return {k: v.clone() for k, v in per_sub[0].items()}
        return {k: torch.cat([s[k] for s in per_sub]) for k in per_sub[0]}

    def _to_tensordict(self, out: dict[NestedKey, torch.Tensor]) -> TensorDictBase:
        if self._flat_keys:
            # every entry is built here with the batch shape and device of the specs
            return TensorDict._new_unsafe(out, batch_size=self.batch_size, device=self.device)
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    def _out(self, value: torch.Tensor) -> torch.Tensor:
        # A blocking copy: torchrl reads done / observation on the host right after the
        # step, and a non_blocking device-to-host copy would need a stream sync first.
        return value.to(self.device) if self._to_out else value

    def request_reconfigure(self) -> None:
        """Makes the next full reset load new models (ManiSkill's ``reconfigure=True``).

        A partial reset cannot reconfigure on the GPU, so the request waits for a reset
        of the whole batch (:func:`~torchrl_drs.metrics.evaluate` does one per round).

        Examples:
            >>> env = ManiSkillEnv("PickCube-v1", num_envs=1, seed=0, max_episode_steps=4)
            >>> env.request_reconfigure()
            >>> _ = env.reset()  # rebuilds the scene
            >>> env.close()
        """
        self._reconfigure_next = True

    @property
    def reconfigures_itself(self) -> bool:
        """Whether the env loads new models without being asked.

        True when every sub-env has ManiSkill's ``reconfiguration_freq > 0`` (CPU envs
        reconfigure on their own resets) or :attr:`reconfigure_every` is set.
        """
        freqs = [getattr(sub.base, "reconfiguration_freq", 0) or 0 for sub in self._subs]
        return bool(self.reconfigure_every) or bool(freqs and min(freqs) > 0)

    @property
    def model_ids(self) -> list[str | None]:
        """The model (object, faucet, cabinet) each env simulates now, ``None`` where the task has none.

        Read from the task's ``model_ids_loaded`` (our task families and ManiSkill's
        PickSingleYCB / TurnFaucet / OpenCabinet set it per scene at every
        reconfiguration). On the GPU a scene keeps its model until a full reset
        reconfigures the env.
        """
        out: list[str | None] = []
        for sub in self._subs:
            ids = getattr(sub.base, "model_ids_loaded", None)
            out += [None] * sub.n if ids is None else [str(m) for m in ids][: sub.n]
        return out

    @property
    def episode_seeds(self) -> torch.Tensor:
        """The ManiSkill seed of each env's current episode (int64 ``[num_envs]``).

        ``-1`` before the first reset, and for the envs of a GPU partial reset after its
        first (see the class docs). ``gym.make(env_id, ...).reset(seed=s)`` of a CPU env
        with the same kwargs starts the same episode. See the class Examples.
        """
        return self._episode_seeds.clone()

    def _next_seed(self, i: int) -> int:
        if self._fresh_seed[i]:
            self._fresh_seed[i] = False
            return int(self._seed) + i
        return int(self._seed_rngs[i].integers(0, 2**31 - 1))

    def _set_seed(self, seed: int | None) -> None:
        if seed is None:
            seed = int(torch.randint(0, 2**31 - self.num_envs, ()).item())
        seed = int(seed)
        if seed < 0:
            raise ValueError(f"seed must be >= 0, got {seed}.")
        self._seed = seed
        self._seed_rngs = [np.random.default_rng([seed, i]) for i in range(self.num_envs)]
        self._fresh_seed = [True] * self.num_envs
        # The sub-envs were built (and their models drawn) with ManiSkill's fixed seeds,
        # the same for every CPU env: a task with a model set loads its models anew at the
        # next full reset, from the new seeds (so env i's first episode is the one of
        # gym.make(env_id).reset(seed=seed + i), model included).
        if any(getattr(sub.base, "model_ids_loaded", None) is not None for sub in self._subs):
            self._reconfigure_next = True

    def _render_env0(self) -> None:
        if self._video is None or not self._video.active:
            return
        frame = self._subs[0].base.render_rgb_array()
        if frame is not None:
            self._video.add(frame[0])

    # ------------------------------------------------------------------ EnvBase API
    def _check_open(self) -> None:
        if not self._subs:
            by = f" by {self._closed_by}" if getattr(self, "_closed_by", None) else ""
            raise RuntimeError(
                f"{self!r} is closed{by}; it cannot step or reset. torchrl's Collector closes "
                "its env when it reaches total_frames, and at shutdown() or garbage collection. "
                "Fix: give the collector an env of its own (e.g. a second env for evaluation), "
                "or run it with total_frames=-1, break out of the loop yourself and call "
                "collector.shutdown(close_env=False)."
            )

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        self._check_open()
        partial = tensordict.get("_step", None)
        if partial is not None and not bool(partial.all()):
            raise NotImplementedError(
                "ManiSkillEnv steps every env of the batch; partial steps ('_step') are not supported."
            )
        action = tensordict.get("action")
        if action.device != self._sim_device:
            action = action.to(self._sim_device, non_blocking=True)
        keys = self._state_keys
        if len(self._subs) == 1:
            sub = self._subs[0]
            obs, reward, terminated, truncated, info = sub.env.step(action)
            sub.last = self._state_of(obs, info, keys)
            out = self._gather([sub.last])
            # copies: the sparse reward is ManiSkill's success tensor itself
            reward = reward.to(torch.float32, copy=True).unsqueeze(-1)
            terminated = terminated.clone().unsqueeze(-1)
            truncated = truncated.clone().unsqueeze(-1)
        else:
            states, rewards, terms, truncs = [], [], [], []
            for sub in self._subs:
                obs, reward, terminated, truncated, info = sub.env.step(action[sub.rows])
                sub.last = self._state_of(obs, info, keys)
                states.append(sub.last)
                rewards.append(reward)
                terms.append(terminated)
                truncs.append(truncated)
            out = self._gather(states)
            # torch.cat copies
            reward = torch.cat(rewards).to(torch.float32).unsqueeze(-1)
            terminated = torch.cat(terms).unsqueeze(-1)
            truncated = torch.cat(truncs).unsqueeze(-1)
        self._steps_since_reconfigure += 1
        if self.reconfigure_every and self._steps_since_reconfigure >= self.reconfigure_every:
            # every episode ends here (truncated, not terminated: bootstrapping goes on), so
            # that the full reset torchrl does next can load new models (see the class docs)
            truncated = torch.ones_like(truncated)
            self._reconfigure_next = True
        out["reward"] = reward
        out["terminated"] = terminated
        out["truncated"] = truncated
        out["done"] = terminated | truncated
        if self._to_out:
            out = {k: self._out(v) for k, v in out.items()}
        if self._video is not None:
            self._render_env0()
            if bool(out["done"][0]):
                self._video.end_episode()
        return self._to_tensordict(out)

    def _step_proc_data(self, next_tensordict_out: TensorDictBase) -> TensorDictBase:
        # EnvBase's version reshapes the reward and fills in missing done keys; _step
        # already writes reward [B, 1] and done / terminated / truncated [B, 1], and
        # skipping the generic pass saves ~1-2% of a CPU PickCube step.
        if self._run_type_checks:
            return super()._step_proc_data(next_tensordict_out)
        return next_tensordict_out

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        self._check_open()
        mask = None if tensordict is None else tensordict.get("_reset", None)
        if mask is not None:
            mask = mask.reshape(self.num_envs).to("cpu", torch.bool)
            if bool(mask.all()):
                mask = None
        # a full reset loads new models when one is due (reconfigure_every, or asked for)
        options = {"reconfigure": True} if mask is None and self._reconfigure_next else None
        if mask is None:
            self._reconfigure_next = False
            self._steps_since_reconfigure = 0
        for sub in self._subs:
            rows = torch.arange(sub.start, sub.start + sub.n)
            local = torch.ones(sub.n, dtype=torch.bool) if mask is None else mask[sub.rows]
            if not bool(local.any()):
                continue
            idx = rows[local]
            seeds = [self._next_seed(int(i)) for i in idx]
            if sub.n == 1:
                obs, info = sub.env.reset(seed=seeds[0], options=options)
            elif bool(local.all()):
                obs, info = sub.env.reset(seed=seeds, options=options)
            else:
                # ManiSkill 3.0.1 mishandles seed lists on partial resets (it replaces the
                # whole batch's seed arrays); its unseeded partial reset draws the initial
                # states from torch's global generator, so seed that, in a fork.
                obs, info = self._partial_reset(sub, local, seeds[0])
                # one seed drove the whole partial reset: the other envs' episodes have no
                # ManiSkill seed of their own (their streams still advance, to stay aligned)
                seeds = [seeds[0]] + [-1] * (len(seeds) - 1)
            self._episode_seeds[idx] = torch.tensor(seeds, dtype=torch.int64)
            sub.last = self._state_of(obs, info, self._state_keys)
            if sub.start == 0 and bool(local[0]) and self._video is not None:
                self._video.end_episode()  # an episode cut short by a reset
                self._render_env0()
        out = self._gather([sub.last for sub in self._subs])
        false = torch.zeros(self.num_envs, 1, dtype=torch.bool, device=self.device)
        if self._to_out:
            out = {k: self._out(v) for k, v in out.items()}
        out["done"] = false
        out["terminated"] = false.clone()
        out["truncated"] = false.clone()
        return self._to_tensordict(out)

    def _partial_reset(self, sub: _SubEnv, local: torch.Tensor, seed: int) -> tuple[Any, Any]:
        env_idx = local.nonzero().squeeze(-1).to(self._sim_device)
        devices = [self._sim_device.index or 0] if self._sim_device.type == "cuda" else []
        with torch.random.fork_rng(devices=devices):
            torch.manual_seed(seed)
            return sub.env.reset(options={"env_idx": env_idx})

    def close(self, *, raise_if_closed: bool = True) -> None:
        """Writes an unfinished video episode and closes the ManiSkill envs."""
        if getattr(self, "_video", None) is not None:
            if len(self._video._frames) > 1:
                self._video.close()
            self._video._frames.clear()
        if getattr(self, "_subs", None):
            # who closed it, for the error a later step raises (usually a Collector)
            self._closed_by = _closer()
        for sub in getattr(self, "_subs", []):
            with contextlib.suppress(Exception):
                sub.env.close()
        self._subs = []
        self.is_closed = True

    @property
    def video_paths(self) -> list[Path]:
        """The video files written so far (empty without ``record_video``; see the class docs)."""
        return [] if self._video is None else list(self._video.paths)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(env_id={self.env_id!r}, num_envs={self.num_envs}, "
            f"sim_backend={self.sim_backend!r}, obs_mode={self.obs_mode!r}, "
            f"reward_mode={self.reward_mode!r}, control_mode={self.control_mode!r}, "
            f"device={self.device})"
        )
