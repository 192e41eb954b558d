"""Demonstrations: the reference implementation's .pkl format (read without running code) and
ManiSkill's .h5 trajectories (replayed into the training observation layout)."""

from __future__ import annotations

import io
import json
import os
import pickle
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase

__all__ = [
    "AgentDemonstrator",
    "UnsafePickleError",
    "load_maniskill_demos",
    "load_reference_demos",
    "record_scripted_demos",
    "restricted_load",
    "rollout_demos",
]

# The only globals a pickle of plain numpy arrays needs (numpy 1 and numpy 2 names).
_ALLOWED_GLOBALS = {
    ("numpy", "dtype"),
    ("numpy", "ndarray"),
    ("numpy.core.numeric", "_frombuffer"),
    ("numpy._core.numeric", "_frombuffer"),
    ("numpy.core.multiarray", "_reconstruct"),
    ("numpy._core.multiarray", "_reconstruct"),
}


class UnsafePickleError(pickle.UnpicklingError):
    """A pickle asked for something other than plain numpy arrays.

    Raised while a demo file is read (:func:`restricted_load`,
    :func:`load_reference_demos`), before anything the pickle names can run.

    Examples:
        >>> import os, pickle, tempfile
        >>> with tempfile.NamedTemporaryFile(suffix=".pkl") as f:
        ...     _ = f.write(pickle.dumps([{"observations": [os.system]}])); f.flush()
        ...     load_reference_demos(f.name)
        Traceback (most recent call last):
        ...
        torchrl_drs.demos.UnsafePickleError: Refusing to load posix.system: this file may run code when unpickled. Only numpy arrays, lists, dicts and numbers are accepted in demo files.
    """


class _NumpyOnlyUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        if (module, name) not in _ALLOWED_GLOBALS:
            raise UnsafePickleError(
                f"Refusing to load {module}.{name}: this file may run code when unpickled. "
                "Only numpy arrays, lists, dicts and numbers are accepted in demo files."
            )
        return super().find_class(module, name)


def restricted_load(data: bytes) -> Any:
    """Unpickles ``data`` allowing only what numpy arrays need; object arrays are refused.

    Examples:
        >>> import pickle, numpy as np
        >>> restricted_load(pickle.dumps([{"x": np.ones(2)}]))[0]["x"]
        array([1., 1.])
        >>> restricted_load(pickle.dumps(print))
        Traceback (most recent call last):
        ...
        torchrl_drs.demos.UnsafePickleError: Refusing to load builtins.print: ...
    """
    obj = _NumpyOnlyUnpickler(io.BytesIO(data)).load()
    _reject_object_arrays(obj)
    return obj


def _reject_object_arrays(obj: Any) -> None:
    if isinstance(obj, np.ndarray):
        if obj.dtype.hasobject:
            raise UnsafePickleError("Refusing a numpy array of Python objects in a demo file.")
    elif isinstance(obj, dict):
        for v in obj.values():
            _reject_object_arrays(v)
    elif isinstance(obj, (list, tuple)):
        for v in obj:
            _reject_object_arrays(v)


def load_reference_demos(path: str | os.PathLike) -> TensorDict:
    """Loads the reference DrS demo file (a pickled list of ``{"observations": [T+1 arrays]}``).

    These are the demo files released with the reference implementation
    (``PickAndPlace_100.pkl``, ``TurnFaucet_100.pkl``, ``OpenCabinetDoor_200.pkl``;
    ManiSkill2 observation layouts, the designed stage indicators in the last
    dimensions).

    The file is read through a restricted unpickler (:func:`restricted_load`):
    anything but numpy arrays raises :class:`UnsafePickleError` before any of it
    runs.

    Returns:
        a TensorDict with one row per transition: ``("next", "observation")``
        (float32, each trajectory's observations after the first) and
        ``"episode"`` (int64, the trajectory index).

    Examples:
        >>> import pickle, tempfile, numpy as np
        >>> demos = [{"observations": [np.zeros(3), np.ones(3), np.ones(3)]}]
        >>> with tempfile.NamedTemporaryFile(suffix=".pkl") as f:
        ...     _ = f.write(pickle.dumps(demos)); f.flush()
        ...     td = load_reference_demos(f.name)
        >>> td["next", "observation"].shape, td["episode"].tolist()
        (torch.Size([2, 3]), [0, 0])
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"Demo file {str(path)!r} does not exist.")
    obj = restricted_load(path.read_bytes())
    if not isinstance(obj, list) or not obj:
        raise ValueError(
            f"{str(path)!r}: expected a non-empty list of trajectories, got {type(obj).__name__}."
        )
    obs_rows, episodes = [], []
    dim = None
    for i, traj in enumerate(obj):
        if not isinstance(traj, dict) or "observations" not in traj:
            raise ValueError(f"{str(path)!r}: trajectory {i} has no 'observations' entry.")
        arr = np.asarray(np.stack([np.asarray(o) for o in traj["observations"]]), dtype=np.float32)
        if arr.ndim != 2 or arr.shape[0] < 2:
            raise ValueError(
                f"{str(path)!r}: trajectory {i} observations have shape {arr.shape}; "
                "expected [T+1, obs_dim] with T >= 1."
            )
        if dim is None:
            dim = arr.shape[1]
        elif arr.shape[1] != dim:
            raise ValueError(
                f"{str(path)!r}: trajectory {i} has obs_dim {arr.shape[1]}, earlier ones {dim}."
            )
        obs_rows.append(torch.from_numpy(arr[1:]))
        episodes.append(torch.full((arr.shape[0] - 1,), i, dtype=torch.long))
    obs = torch.cat(obs_rows)
    if not torch.isfinite(obs).all():
        raise ValueError(f"{str(path)!r}: demo observations contain NaN or inf.")
    return TensorDict(
        next=TensorDict(observation=obs, batch_size=obs.shape[:1]),
        episode=torch.cat(episodes),
        batch_size=obs.shape[:1],
    )


def load_maniskill_demos(
    path: str | os.PathLike,
    indicators: dict[str, str],
    success_key: str = "success",
    *,
    atol: float = 1e-3,
    env_overrides: dict[str, Any] | None = None,
    reward_mode: str | None = None,
) -> TensorDict:
    """Replays a ManiSkill trajectory file (``.h5`` + ``.json``) into the training layout.

    The observations must be state observations (``obs_mode="state"``, as in
    training). The stage indicators come from each trajectory's ``info/<key>`` datasets
    ([T+1], reset first), which ``drs-demos`` writes. ManiSkill's own files (e.g. its
    motion-planning demos) lack them: those episodes are replayed on the CPU simulator
    (reset with the recorded arguments, set to the recorded first env state, the
    recorded actions stepped) to read the info entries; a replay whose observations
    drift from the recorded ones by more than ``atol`` raises (contact-rich replays on
    PhysX CPU are not always reproducible). Either way the rows pass through
    :class:`~torchrl_drs.stages.StageIndicatorTransform` (the trainer's own), so
    observations carry the same appended indicators as in training.

    Args:
        path: the ``.h5`` file (its ``.json`` beside it).
        indicators (dict): stage name -> info key, in stage order (the task config's).
        success_key (str): the success info key. Defaults to ``"success"``.
        atol (float): largest allowed |replayed - recorded| observation difference.
        env_overrides (dict, optional): env kwargs replacing the recorded ones.
        reward_mode (str, optional): also return the env's reward of every step in
            this ManiSkill reward mode, as ``("next", "reward")``: the recorded
            ``rewards`` when the file was recorded in this mode (its ``.json``
            ``env_info.env_kwargs.reward_mode``; a file that names none was recorded in
            the env class's default, ManiSkill's first supported mode), those of the
            replay for files that are replayed anyway. A stored file of another mode
            raises (re-record it with ``drs-demos --reward-mode``: a replay to relabel
            it would drift).
            ``None`` (the default): no reward (stage rewards are computed at sample
            time).

    Returns:
        a TensorDict with a row per transition: ``"observation"``, ``"action"``,
        ``"stage"``, ``("next", "observation")``, ``("next", "stage")``,
        ``("next", success_key)``, ``("next", "reward")`` with ``reward_mode``, and
        ``"episode"``.

    Examples:
        >>> demos = load_maniskill_demos("demos/pick_place_train.h5",
        ...     {"grasped": "is_grasped", "placed": "is_obj_placed"})  # doctest: +SKIP
    """
    import gymnasium as gym
    import h5py

    from torchrl_drs.envs.maniskill.env import _import_maniskill
    from torchrl_drs.stages import StageIndicatorTransform

    path = Path(path)
    meta_path = path.with_suffix(".json")
    for p in (path, meta_path):
        if not p.is_file():
            raise FileNotFoundError(
                f"ManiSkill demos: {str(p)!r} does not exist (a trajectory is an .h5 file "
                "with a .json of the same name beside it)."
            )
    meta = json.loads(meta_path.read_text())
    env_info = meta.get("env_info", {})
    env_id = env_info.get("env_id")
    _import_maniskill()
    from mani_skill.utils.registration import REGISTERED_ENVS

    if env_id not in REGISTERED_ENVS:
        raise ValueError(
            f"{str(meta_path)!r}: env_info.env_id={env_id!r} is not a ManiSkill env here; "
            "expected the id of a registered ManiSkill3 env."
        )
    kwargs = dict(env_info.get("env_kwargs", {}))
    kwargs.update(num_envs=1, sim_backend="physx_cpu", render_backend="none", render_mode=None)
    if env_info.get("max_episode_steps"):
        kwargs["max_episode_steps"] = env_info["max_episode_steps"]
    # a file that names no mode was recorded in the env class's default (its first)
    recorded_mode = kwargs.get("reward_mode")
    if recorded_mode is None:
        recorded_mode = REGISTERED_ENVS[env_id].cls.SUPPORTED_REWARD_MODES[0]
        named = (
            f"names no env_info.env_kwargs.reward_mode (so {recorded_mode!r}, {env_id}'s default)"
        )
    else:
        named = f"has env_info.env_kwargs.reward_mode={recorded_mode!r}"
    kwargs.update(env_overrides or {})
    if reward_mode is not None:
        kwargs["reward_mode"] = reward_mode  # a replay computes this mode's reward
    env: Any = None
    stages = StageIndicatorTransform(indicators, success_key=success_key)
    keys = [*indicators.values(), success_key]

    rows = []
    try:
        with h5py.File(path, "r") as f:
            for i, ep in enumerate(meta.get("episodes", [])):
                name = f"{str(path)!r} episode {ep['episode_id']}"
                traj = f[f"traj_{ep['episode_id']}"]
                actions = torch.as_tensor(np.asarray(traj["actions"]), dtype=torch.float32)
                recorded = (
                    torch.as_tensor(np.asarray(traj["obs"]), dtype=torch.float32)
                    if "obs" in traj
                    else None
                )
                if recorded is not None and recorded.ndim != 2:
                    raise ValueError(
                        f"{name}: obs has shape {tuple(recorded.shape)}; expected flat state "
                        "observations [T+1, D] (record with obs_mode='state')."
                    )
                stored = "info" in traj and all(k in traj["info"] for k in keys)
                rewards = None
                if recorded is not None and stored:
                    obs = recorded
                    flags = {k: torch.as_tensor(np.asarray(traj["info"][k])) for k in keys}
                    if reward_mode is not None:
                        if recorded_mode != reward_mode:
                            raise ValueError(
                                f"{str(meta_path)!r} {named}; the run's reward needs the "
                                f"demos' rewards in {reward_mode!r}. Fix: record the demos in "
                                f"that mode (drs-demos ... --reward-mode {reward_mode}; the "
                                "same seed records the same episodes), or use a stage reward "
                                "(reward.formulation), which needs none."
                            )
                        rewards = _recorded_rewards(traj, name, reward_mode, len(actions))
                else:  # replay to read the info entries the file lacks
                    if env is None:
                        env = gym.make(env_id, **kwargs)
                    obs, flags, replayed = _replay(env, ep, traj, actions, keys)
                    rewards = replayed if reward_mode is not None else None
                    if recorded is not None:
                        err = float((obs - recorded).abs().max())
                        if err > atol:
                            raise ValueError(
                                f"{name}: the replay drifts from the recorded observations by "
                                f"{err:.3g} (> atol={atol}). The file was recorded with another "
                                "simulator version or settings."
                            )
                td = TensorDict(observation=obs, batch_size=obs.shape[:1])
                for k, v in flags.items():
                    td.set(k, v.reshape(-1).bool())
                rows.append(_rows(stages(td), actions, i, success_key, rewards))
    finally:
        if env is not None:
            env.close()
    if not rows:
        raise ValueError(f"{str(path)!r}: the trajectory file holds no episodes.")
    return torch.cat(rows)


def _recorded_rewards(traj: Any, name: str, reward_mode: str, n: int) -> torch.Tensor:
    """The ``rewards`` [T] a trajectory recorded (in ``reward_mode``, checked by the caller)."""
    if "rewards" not in traj or len(traj["rewards"]) != n:
        found = tuple(traj["rewards"].shape) if "rewards" in traj else "none"
        raise ValueError(
            f"{name}: expected a rewards dataset of {n} steps (one per action), found "
            f"{found} (a file recorded with RecordEpisode(record_reward=False)?). Fix: record "
            f"the demos again with their rewards (drs-demos ... --reward-mode {reward_mode}), "
            "or use a stage reward (reward.formulation), which needs none."
        )
    return torch.as_tensor(np.asarray(traj["rewards"]), dtype=torch.float32)


def _replay(
    env: Any, ep: dict[str, Any], traj: Any, actions: torch.Tensor, keys: list[str]
) -> tuple[torch.Tensor, dict[str, torch.Tensor], torch.Tensor]:
    """Observations [T+1, D], info flags [T+1] and rewards [T] of one recorded episode, re-simulated."""
    from mani_skill.trajectory.utils import index_dict

    base = env.unwrapped
    env.reset(**ep.get("reset_kwargs", {}))
    if "env_states" in traj:
        base.set_state_dict(_to_torch(index_dict(traj["env_states"], 0)))
    obs, infos, rewards = [base.get_obs()], [base.get_info()], []
    for a in actions:
        o, r, _, _, info = env.step(a.reshape(1, -1))
        obs.append(o)
        infos.append(info)
        rewards.append(torch.as_tensor(r, dtype=torch.float32).reshape(()))
    flags = {k: torch.stack([torch.as_tensor(i[k]).reshape(()) for i in infos]) for k in keys}
    return torch.cat(obs).float(), flags, torch.stack(rewards)


def _rows(
    seq: TensorDict,
    actions: torch.Tensor,
    episode: int,
    success_key: str,
    rewards: torch.Tensor | None = None,
) -> TensorDict:
    """Transitions from one episode's T+1 steps (observations with indicators, stages; rewards [T] if given)."""
    n = len(actions)
    if seq.shape[0] != n + 1:
        raise ValueError(f"demo episode {episode}: {seq.shape[0]} observations for {n} actions.")
    nxt = TensorDict(
        observation=seq["observation"][1:],
        stage=seq["stage"][1:],
        **{success_key: seq[success_key][1:].reshape(-1, 1)},
        batch_size=[n],
    )
    if rewards is not None:
        nxt.set("reward", rewards.reshape(n, 1))
    return TensorDict(
        observation=seq["observation"][:-1],
        stage=seq["stage"][:-1],
        action=actions,
        episode=torch.full((n,), episode, dtype=torch.long),
        next=nxt,
        batch_size=[n],
    )


def _to_torch(d: Any) -> Any:
    if isinstance(d, dict):
        return {k: _to_torch(v) for k, v in d.items()}
    return torch.as_tensor(np.asarray(d))[None]


class AgentDemonstrator:
    """A trained agent as the demonstrator of :func:`record_scripted_demos` (the paper's demos).

    The paper recorded its demos from RL agents trained with a dense reward; a scripted
    policy leaves a signature a discriminator can learn instead of task progress
    (``docs/findings.md``). Called as ``demonstrator(unwrapped_env, phase)``, it returns
    the agent's greedy action on the observation the trainer gave it: ManiSkill's
    state (``get_obs()``, what :class:`~torchrl_drs.envs.ManiSkillEnv` returns) with
    the stage indicators appended by ``stages`` (the run's
    :class:`~torchrl_drs.stages.StageIndicatorTransform`, fed ManiSkill's
    ``evaluate()``), and the phase unchanged.

    Args:
        policy: the agent's acting module (``agent.policy``, e.g. from
            :func:`~torchrl_drs.agents.load_agent`), reading ``"observation"`` and
            writing ``"action"``.
        stages: the transform that appended the indicators to the agent's observation
            in training; ``None`` for an agent trained on the bare observation.

    Examples:
        >>> import torch
        >>> from torchrl.data import Bounded
        >>> from torchrl_drs.agents import SACAgent
        >>> agent = SACAgent(3, Bounded(-1.0, 1.0, shape=(2,)), hidden=8, depth=1)
        >>> class Env:  # what the recorder passes: an unwrapped ManiSkill env
        ...     def get_obs(self):
        ...         return torch.zeros(1, 3)
        >>> action, phase = AgentDemonstrator(agent.policy)(Env(), 0)
        >>> action.shape, phase
        (torch.Size([1, 2]), 0)
    """

    def __init__(self, policy: Any, stages: Any = None) -> None:
        self.policy = policy
        self.stages = stages

    def __call__(self, base: Any, phase: Any) -> tuple[torch.Tensor, Any]:
        from torchrl.envs.utils import ExplorationType, set_exploration_type

        obs = base.get_obs()
        if not isinstance(obs, torch.Tensor):
            raise TypeError(
                f"AgentDemonstrator needs a flat state observation (obs_mode='state'), got "
                f"{type(obs).__name__}."
            )
        td = TensorDict({"observation": obs.float()}, batch_size=[obs.shape[0]])
        if self.stages is not None:
            info = base.evaluate()
            td.update({k: v for k, v in info.items() if isinstance(v, torch.Tensor)})
            td = self.stages(td)
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            action = self.policy(td)["action"]
        return action.detach().cpu(), phase


def record_scripted_demos(
    env_id: str,
    policy: Any,
    num: int,
    out: str | os.PathLike,
    *,
    control_mode: str,
    info_keys: tuple[str, ...],
    seed: int = 0,
    max_attempts: int | None = None,
    max_episode_steps: int = 100,
    verbose: bool = True,
    source_desc: str = "scripted",
    source_type: str = "scripted",
    action_noise: float = 0.0,
    stratify: bool = False,
    allow_missing_models: bool = True,
    reward_mode: str = "sparse",
    **env_kwargs: Any,
) -> dict[str, Any]:
    """Records ``num`` successful episodes of a scripted ``policy`` in ManiSkill's trajectory format.

    Episode ``i`` is reset with seed ``seed + i`` on one CPU env (``obs_mode="state"``);
    ``policy(unwrapped_env, phase) -> (action [1, A], next phase)`` starts each episode
    at phase 0. Only successful episodes are kept, through ManiSkill's own
    ``RecordEpisode`` wrapper (``.h5`` + ``.json``: actions, env states, observations,
    success), and each also gets ``info/<key>`` ([T+1], from the reset on) for
    ``info_keys``: the stage indicators, which ManiSkill's format lacks and
    :func:`load_maniskill_demos` reads without a replay (contact-rich replays on
    PhysX CPU are not bit-reproducible).

    Demos that look like an agent's: ``action_noise`` adds Gaussian noise of that
    standard deviation to every executed action dimension (clipped to the action
    space); the trajectory records what was executed, so the demos carry no
    saturated or constant commands a discriminator could learn instead of task
    progress (check with :func:`torchrl_drs.diagnostics.first_row_separability`).
    Models: every saved episode is counted per model (the env's ``model_ids_loaded``,
    where it has one); the counts are returned and written into the ``.json`` (each
    episode's ``model_id``, and the set's ``per_model``); ``stratify=True`` keeps at most
    ``ceil(num / n_models)`` demos of a model, so the set covers the models evenly;
    ``allow_missing_models=False`` refuses a set that leaves a model of the env's
    set out (e.g. a door the script never opens), naming those models.

    ``reward_mode`` is the env's while recording: the file's ``rewards`` are that
    mode's (ManiSkill's ``RecordEpisode`` records what ``step`` returned) and its
    ``.json`` says which. It changes nothing else (same seed, same episodes). A
    run on the env's own reward with demos in the agent's batches (``reward=dense
    algo.demo_ratio=...``) needs demos recorded in its mode.

    ``source_type`` / ``source_desc`` go into the trajectory file's metadata
    (``"scripted"`` or ``"rl"`` for an :class:`AgentDemonstrator`, and which policy).

    Returns:
        ``{"demos", "attempts", "success_rate", "seconds", "steps_per_demo",
        "per_model"}`` (``per_model``: model id -> demos, when the env has models).

    Examples:
        >>> from torchrl_drs.envs.maniskill.tasks.pick_place import ENV_ID, scripted_action
        >>> record_scripted_demos(ENV_ID, scripted_action, 2, "/tmp/d.h5",
        ...     control_mode="pd_ee_delta_pos", info_keys=("success",))  # doctest: +SKIP
    """
    import time

    import gymnasium as gym
    from mani_skill.utils.wrappers.record import RecordEpisode

    from torchrl_drs.envs.maniskill.env import REWARD_MODES, _import_maniskill

    _import_maniskill()
    if reward_mode not in REWARD_MODES:
        raise ValueError(
            f"record_scripted_demos: reward_mode must be one of {list(REWARD_MODES)}, got "
            f"{reward_mode!r}."
        )
    out = Path(out)
    if out.suffix != ".h5":
        raise ValueError(
            f"out must name a .h5 file (ManiSkill's trajectory format), got {str(out)!r}."
        )
    out.parent.mkdir(parents=True, exist_ok=True)
    env = gym.make(
        env_id,
        num_envs=1,
        obs_mode="state",
        control_mode=control_mode,
        reward_mode=reward_mode,
        render_mode=None,
        render_backend="none",
        sim_backend="physx_cpu",
        max_episode_steps=max_episode_steps,
        **env_kwargs,
    )
    models = [str(m) for m in getattr(env.unwrapped, "all_model_ids", [])]
    if not allow_missing_models and models and num < len(models):
        env.close()
        raise ValueError(
            f"record_scripted_demos: num={num} demos cannot cover the {len(models)} models of "
            f"{env_id} ({env_kwargs}). Fix: num >= {len(models)}, or allow_missing_models=True."
        )
    # recorded under a temporary name, renamed onto ``out`` only when the set is complete:
    # a refused or failed recording leaves an existing file as it was
    partial = out.with_name(f".{out.stem}.partial.h5")

    def discard_partial() -> None:  # a refused or failed recording leaves no partial files
        partial.unlink(missing_ok=True)
        partial.with_suffix(".json").unlink(missing_ok=True)

    env = RecordEpisode(
        env,
        output_dir=str(out.parent),
        trajectory_name=partial.stem,
        save_video=False,
        save_on_reset=False,
        source_type=source_type,
        source_desc=source_desc,
    )
    base = env.unwrapped
    max_attempts = max_attempts if max_attempts is not None else 3 * num + 10
    quota = -(-num // len(models)) if stratify and models else None
    per_model: dict[str, int] = dict.fromkeys(models, 0)
    dropped: dict[str, int] = {}  # successes left out because their model had its quota
    saved_models: list[str | None] = []  # the model of each saved episode, in file order
    low = torch.as_tensor(base.single_action_space.low, dtype=torch.float32)
    high = torch.as_tensor(base.single_action_space.high, dtype=torch.float32)
    noise_rng = torch.Generator().manual_seed(seed)
    done, attempts, steps, t0 = 0, 0, 0, time.perf_counter()
    try:
        while done < num:
            if attempts >= max_attempts:
                head = (
                    f"record_scripted_demos: only {done} of {num} episodes of {env_id} by "
                    f"{source_desc} succeeded in {attempts} attempts ({env_kwargs})."
                )
                raise RuntimeError(_attempts_error(head, per_model, dropped, quota))
            _, info = env.reset(seed=seed + attempts)
            attempts += 1
            phase, t, infos = np.asarray(0), 0, [info]
            model = str(base.model_ids_loaded[0]) if hasattr(base, "model_ids_loaded") else None
            while True:
                action, phase = policy(base, phase)
                if action_noise > 0:  # executed (and recorded) = scripted + noise
                    noise = torch.randn(action.shape, generator=noise_rng) * action_noise
                    action = torch.maximum(torch.minimum(action + noise, high), low)
                _, _, terminated, truncated, info = env.step(action)
                infos.append(info)
                t += 1
                if bool(terminated[0]) or bool(truncated[0]):
                    break
            full = quota is not None and model is not None and per_model.get(model, 0) >= quota
            success = bool(info["success"][0])
            if success and full:  # left out: its model has its quota (stratify)
                dropped[model] = dropped.get(model, 0) + 1
            if success and not full:
                env.flush_trajectory(save=True)
                # RecordEpisode has no public handle on the group it just wrote; its open
                # file and episode counter are the only way to add the indicators beside it
                group = env._h5_file[f"traj_{env._episode_id}"]
                for k in info_keys:
                    group.create_dataset(
                        f"info/{k}", data=np.array([bool(i[k][0]) for i in infos]), dtype=bool
                    )
                done, steps = done + 1, steps + t
                saved_models.append(model)
                if model is not None:
                    per_model[model] = per_model.get(model, 0) + 1
            else:
                env.flush_trajectory(save=False)
            if verbose and attempts % 10 == 0:
                left_out = sum(dropped.values())
                print(
                    f"  {done}/{num} demos, {attempts} attempts"
                    + (
                        f" ({left_out} more successes over a model's quota of {quota})"
                        if left_out
                        else ""
                    )
                )
    except BaseException:
        env.close()
        discard_partial()
        raise
    env.close()  # RecordEpisode writes the .json here
    seconds = time.perf_counter() - t0
    stats: dict[str, Any] = {
        "demos": float(done),
        "attempts": float(attempts),
        "success_rate": done / attempts,
        "seconds": seconds,
        "steps_per_demo": steps / max(done, 1),
    }
    if per_model:
        stats["per_model"] = per_model
        missing = [m for m, n in per_model.items() if n == 0]
        if verbose:
            print(f"  demos per model: {per_model}")
        if missing and not allow_missing_models:
            discard_partial()
            raise RuntimeError(
                f"record_scripted_demos: no demo of {len(missing)} of the {len(per_model)} models "
                f"({missing[:8]}): the set would leave them out of the top stage buffer. "
                "Fix: raise max_attempts, improve the policy for those models, or keep the set "
                "as it is (allow_missing_models=True; drs-demos --allow-missing-models)."
            )
        try:
            _write_models(partial.with_suffix(".json"), saved_models, per_model)
        except BaseException:  # as for a failed recording: an existing ``out`` stays as it was
            discard_partial()
            raise
    os.replace(partial, out)
    os.replace(partial.with_suffix(".json"), out.with_suffix(".json"))
    if verbose:
        print(
            f"wrote {out} (+ .json): {done} demos in {attempts} attempts "
            f"({stats['success_rate']:.0%} of attempts succeeded), {seconds:.1f} s, "
            f"{stats['steps_per_demo']:.0f} steps per demo"
        )
    return stats


def _attempts_error(
    head: str, per_model: dict[str, int], dropped: dict[str, int], quota: int | None
) -> str:
    """The message of a recording that ran out of attempts: ``head``, then why and the fix.

    With ``stratify`` a success of a model that already has its ``quota`` of demos is
    left out; when some models never succeed, such a set cannot reach ``num`` however
    many attempts it gets, so the message names the full models, the ones without a
    demo and ``--no-stratify``.

    Examples:
        >>> print(_attempts_error("only 3 of 4 succeeded.", {"a": 2, "b": 1}, {}, None))
        only 3 of 4 succeeded. Fix: raise max_attempts, or improve the policy for these models.
        >>> print(_attempts_error("only 2 of 4 succeeded.", {"a": 2, "b": 0}, {"a": 5}, 2))
        ... # doctest: +NORMALIZE_WHITESPACE
        only 2 of 4 succeeded. 5 more successes were left out because their model already
        had its quota of 2 demos (stratify): {'a': 5}; no demo yet of 1 of the 2 models
        (['b']). Fix: keep every success (stratify=False; drs-demos --no-stratify), raise
        max_attempts, or improve the policy for the models without a demo.
    """
    if not dropped:
        return f"{head} Fix: raise max_attempts, or improve the policy for these models."
    missing = [m for m, n in per_model.items() if n == 0]
    return (
        f"{head} {sum(dropped.values())} more successes were left out because their model "
        f"already had its quota of {quota} demos (stratify): {dropped}; no demo yet of "
        f"{len(missing)} of the {len(per_model)} models ({missing[:8]}). Fix: keep every "
        "success (stratify=False; drs-demos --no-stratify), raise max_attempts, or improve "
        "the policy for the models without a demo."
    )


def _write_models(
    meta_path: Path, saved_models: list[str | None], per_model: dict[str, int]
) -> None:
    """Adds each episode's ``model_id`` and the set's ``per_model`` counts to a trajectory ``.json``.

    ManiSkill's ``RecordEpisode`` records no model id; with it beside each episode a
    set's coverage of the env's models can be checked from the file alone. Readers of
    the format (ManiSkill's ``replay_trajectory``, :func:`load_maniskill_demos`) read
    the keys they name, so the extra ones are ignored.
    """
    meta = json.loads(meta_path.read_text())
    episodes = meta.get("episodes", [])
    if len(episodes) != len(saved_models):  # RecordEpisode wrote another episode list
        raise RuntimeError(
            f"record_scripted_demos: {meta_path} lists {len(episodes)} episodes, "
            f"{len(saved_models)} were saved; not adding model ids to it."
        )
    for episode, model in zip(episodes, saved_models, strict=True):
        episode["model_id"] = model
    meta["per_model"] = per_model
    meta_path.write_text(json.dumps(meta, indent=2))


def rollout_demos(
    env: Any,
    policy: Any,
    num_episodes: int,
    max_steps: int,
    *,
    success_key: str = "success",
    max_rollouts: int = 100,
) -> TensorDict:
    """Successful episodes of ``policy`` on a batched TorchRL env, one row per transition.

    Rolls ``env`` (with its :class:`~torchrl_drs.StageIndicatorTransform` appended, so
    the rows are in the trainer's layout) for ``max_steps`` steps at a time, keeps the
    first episode of every env that ends in ``success_key``, until ``num_episodes``.
    ``max_steps`` must reach every env's time limit (each env ends its first episode).
    What ``drs-learn demos=<file>.pt`` reads is ``torch.save(result.to_dict(), file)``.

    Returns:
        A flat TensorDict ``[rows]`` with the rollout's keys and ``"episode"`` (int64,
        ``0..num_episodes-1``; rows of an episode contiguous and in time order).

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_drs import StageIndicatorTransform
        >>> from torchrl_drs.envs.toy.point_pick_place import PointPickPlaceEnv, scripted_action
        >>> env = TransformedEnv(PointPickPlaceEnv(16, max_steps=100, seed=0),
        ...     StageIndicatorTransform({"grasped": "is_grasped", "placed": "is_placed"}))
        >>> policy = lambda td: td.set("action", scripted_action(td["observation"]))
        >>> demos = rollout_demos(env, policy, 3, max_steps=100)
        >>> demos["episode"].unique().tolist(), bool(demos["next", "success"].any())
        ([0, 1, 2], True)
    """
    if num_episodes < 1:
        raise ValueError(f"rollout_demos: num_episodes must be >= 1, got {num_episodes}.")
    chunks: list[TensorDictBase] = []
    collected = 0
    for _ in range(max_rollouts):
        roll = env.rollout(max_steps, policy, break_when_any_done=False)  # [n_envs, T]
        done = roll["next", "done"].squeeze(-1)
        if not bool(done.any(1).all()):
            raise ValueError(
                f"rollout_demos: max_steps={max_steps} is shorter than an env's episode; "
                "pass at least the env's time limit."
            )
        first_end = done.to(torch.uint8).argmax(1)  # where each env ends its first episode
        ok = roll["next", success_key].reshape(done.shape).gather(1, first_end[:, None])[:, 0]
        steps = torch.arange(done.shape[1], device=done.device)
        keep = (steps <= first_end[:, None]) & ok[:, None]
        ids = ok.long().cumsum(0) - 1 + collected
        roll["episode"] = ids[:, None].expand(done.shape).clone()
        rows = roll[keep]
        chunks.append(rows[rows["episode"] < num_episodes])
        collected = min(num_episodes, collected + int(ok.sum()))
        if collected >= num_episodes:
            return torch.cat(chunks)
    raise RuntimeError(
        f"rollout_demos: the policy succeeded in only {collected} of the requested "
        f"{num_episodes} episodes in {max_rollouts} rollouts of {done.shape[0]} envs."
    )
