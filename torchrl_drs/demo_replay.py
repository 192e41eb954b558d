"""Demonstrations in the agent's replay: a fixed share of every SAC batch drawn from the demos (``algo.demo_ratio``).

This is the RLPD-style "symmetric sampling" lever (Ball et al., 2023): each update's
batch holds ``round(demo_ratio * batch_size)`` demo transitions and the rest from the
agent's own replay buffer. It is not part of DrS (the paper's agent never trains on
its demos; they only feed the discriminator's top stage buffer), so it is off by
default (``algo.demo_ratio: 0.0``) and reported apart from the paper-faithful runs.

The demo rows get the same sample-time reward as the agent's rows (the replay
buffer's reward transform, on the same discriminator), so they carry the reward the
agent is trained on now, not one frozen when they were loaded. On the env's own
reward (``reward=dense`` or ``sparse``), which is not recomputed at sample time, they
carry the reward recorded with them, in the run's reward mode
(``drs-demos --reward-mode``).

Why not torchrl's ``ReplayBufferEnsemble``: its sampler splits a batch evenly among
the buffers it samples (``batch_size // num_buffer_sampled``), so a share other than
1/2 cannot be set, and the agent's buffer would lose its own checkpointing and
``extend`` path. Here the agent's buffer stays the torchrl ``ReplayBuffer`` it was;
the demos sit in a second one of the same kind, with the same transform.
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs import EnvBase

__all__ = ["DemoMixedReplay", "demo_batch_size", "demo_transitions", "make_demo_replay"]


def demo_batch_size(batch_size: int, demo_ratio: float) -> int:
    """Demo rows per batch: ``round(demo_ratio * batch_size)``, at least 1 and fewer than ``batch_size`` when the ratio is above 0.

    Examples:
        >>> demo_batch_size(256, 0.5), demo_batch_size(256, 0.0), demo_batch_size(4, 0.01)
        (128, 0, 1)
    """
    if demo_ratio <= 0:
        return 0
    return min(batch_size - 1, max(1, round(demo_ratio * batch_size)))


def _key_str(key: NestedKey) -> str:
    return key if isinstance(key, str) else str(tuple(key))


def demo_transitions(
    demos: TensorDictBase,
    env: EnvBase,
    keys: list[NestedKey] | None,
    success_key: str = "success",
) -> TensorDict:
    """The demo rows as replay transitions of ``env``: the entries ``keys`` names, shaped as the env writes them.

    A demo file holds what its format records: a rollout of the env (the point tasks'
    ``make_demos``) has every entry; a ManiSkill trajectory (``load_maniskill_demos``)
    has observations, actions, stages and the success flag (and the env's reward with
    ``reward_mode=``), but no ``done`` / ``terminated`` / ``truncated``. Those are
    filled as the env would have written them: ``terminated`` = the next state's
    success (success ends an episode), ``truncated`` = the last row of an episode
    that did not succeed, ``done`` = either; a missing ``reward`` = 0 (a sample-time
    reward replaces it; the caller makes sure there is one). What the demos carry is
    kept. Anything else missing (e.g. ``action`` in the reference ``.pkl`` files,
    which hold observations only) raises.

    Args:
        demos: one row per transition (``"episode"`` marks the episodes when rows of
            several follow each other; without it the rows are one episode).
        env: the training env (its ``fake_tensordict()`` gives each entry's shape and dtype).
        keys: the entries the replay buffer stores (:func:`~torchrl_drs.replay.replay_keys`);
            ``None``: every entry of the env's transitions.
        success_key (str): the success entry under ``"next"``. Defaults to ``"success"``.

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_drs.envs.toy.point_pick_place import PointPickPlaceEnv, make_demos
        >>> from torchrl_drs.stages import StageIndicatorTransform
        >>> env = TransformedEnv(PointPickPlaceEnv(num_envs=2),
        ...     StageIndicatorTransform({"grasped": "is_grasped", "placed": "is_placed"}))
        >>> rows = demo_transitions(make_demos(2), env, ["observation", "action", ("next", "done")])
        >>> sorted(map(str, rows.keys(include_nested=True, leaves_only=True)))
        ["('next', 'done')", 'action', 'observation']
    """
    fake = env.fake_tensordict().reshape(-1)[:1]
    written = set(fake.keys(include_nested=True, leaves_only=True))  # what the env writes
    wanted = list(keys) if keys is not None else list(written)
    if demos.batch_dims == 0:  # e.g. a .pt file of a dict: one row per transition
        demos = demos.clone(recurse=False).auto_batch_size_(batch_dims=1)
    n = demos.shape[0]
    episode = demos.get("episode", torch.zeros(n, dtype=torch.long)).reshape(n)
    last = torch.ones(n, dtype=torch.bool)
    last[:-1] = episode[1:] != episode[:-1]
    nxt = demos.get("next", TensorDict(batch_size=[n]))
    success = nxt.get(success_key, None)
    filled: dict[str, torch.Tensor] = {}
    if success is not None:
        terminated = success.reshape(n).bool()
        filled = {
            "terminated": terminated,
            "truncated": last & ~terminated,
            "done": terminated | last,
            "reward": torch.zeros(n),
        }
    out = TensorDict(batch_size=[n])
    for key in wanted:
        if key not in written:
            continue  # the env does not write it (store_batch skips it too)
        like = fake.get(key)
        value = demos.get(key, None)
        name = key[-1] if isinstance(key, tuple) else key
        if value is None and isinstance(key, tuple) and key[0] == "next" and name in filled:
            value = filled[name]
        if value is None:
            raise ValueError(
                f"algo.demo_ratio: the demos have no entry {_key_str(key)}, which the agent's "
                f"replay transitions hold (the demo file has "
                f"{sorted(map(_key_str, demos.keys(include_nested=True, leaves_only=True)))}). "
                "Demos for the agent's replay need observations, actions and the success flag "
                "of every step (a ManiSkill .h5 from drs-demos, or an env rollout); the "
                "reference .pkl files hold observations only. Fix: use such demos or set "
                "algo.demo_ratio=0."
            )
        value = value.reshape(n, *like.shape[1:]) if value.numel() == n * like[0].numel() else value
        if value.shape[1:] != like.shape[1:]:
            raise ValueError(
                f"algo.demo_ratio: demo entry {_key_str(key)} has shape "
                f"{tuple(value.shape[1:])} per row; the env's transitions have "
                f"{tuple(like.shape[1:])}. The demos were recorded for another env or layout."
            )
        out.set(key, value.to(like.dtype))
    spec = env.action_spec_unbatched
    if "action" in out.keys() and hasattr(spec, "low"):  # a Bounded (continuous) action
        low, high = spec.low.to(out["action"]), spec.high.to(out["action"])
        outside = ((out["action"] < low) | (out["action"] > high)).any(-1)
        if bool(outside.any()):
            raise ValueError(
                f"algo.demo_ratio: {int(outside.sum())} of {n} demo actions lie outside the "
                f"env's action bounds [{spec.low.min().item():g}, {spec.high.max().item():g}] "
                "(the agent cannot take them; its critic would be fit on actions it never "
                "produces). The demos were recorded with another action space or control mode."
            )
    return out


class DemoMixedReplay:
    """A replay that draws a fixed share of each batch from demonstrations, the rest from the agent's replay buffer.

    ``sample()`` returns ``replay_buffer.sample()`` (the agent's rows, its own batch
    size) followed by ``demo_buffer.sample()`` (the demo rows), concatenated: one
    batch of the agent's update. Both buffers apply their own transforms (give the
    demo buffer the same sample-time reward). ``len()`` and everything else is the
    agent's buffer: only sampling is mixed.

    Args:
        replay_buffer: the agent's buffer (its ``batch_size``: the agent rows per batch).
        demo_buffer: the demo buffer (its ``batch_size``: the demo rows per batch).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, ReplayBuffer
        >>> agent_rb = ReplayBuffer(storage=LazyTensorStorage(10), batch_size=3)
        >>> demo_rb = ReplayBuffer(storage=LazyTensorStorage(10), batch_size=1)
        >>> _ = agent_rb.extend(TensorDict(x=torch.zeros(10), batch_size=[10]))
        >>> _ = demo_rb.extend(TensorDict(x=torch.ones(10), batch_size=[10]))
        >>> DemoMixedReplay(agent_rb, demo_rb).sample()["x"].tolist()
        [0.0, 0.0, 0.0, 1.0]
    """

    def __init__(self, replay_buffer: ReplayBuffer, demo_buffer: ReplayBuffer) -> None:
        self.replay_buffer = replay_buffer
        self.demo_buffer = demo_buffer

    def sample(self) -> TensorDictBase:
        """One mixed batch: the agent's rows, then the demo rows."""
        return torch.cat([self.replay_buffer.sample(), self.demo_buffer.sample()])

    def __len__(self) -> int:
        return len(self.replay_buffer)

    def __getattr__(self, name: str) -> Any:  # the agent's buffer for everything else
        return getattr(self.replay_buffer, name)


def make_demo_replay(
    demos: TensorDictBase,
    env: EnvBase,
    replay_buffer: ReplayBuffer,
    keys: list[NestedKey] | None,
    transform: Any,
    batch_size: int,
    success_key: str = "success",
) -> DemoMixedReplay:
    """A :class:`DemoMixedReplay` over the agent's ``replay_buffer`` and ``demos`` (``batch_size`` demo rows per batch).

    ``transform`` is the sample-time reward, built anew for the demo buffer. It may be
    ``None`` only when ``demos`` carry ``("next", "reward")``: the env's own reward,
    as the agent's rows carry it. That it is the same reward (the run's reward mode)
    is the caller's to make sure; the trainer reads it from a ManiSkill ``.h5``
    recorded in that mode (:func:`~torchrl_drs.demos.load_maniskill_demos` checks).

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_drs import StageDiscriminator, StageRewardTransform
        >>> from torchrl_drs.envs.toy.point_pick_place import PointPickPlaceEnv, make_demos
        >>> from torchrl_drs.stages import StageIndicatorTransform
        >>> env = TransformedEnv(PointPickPlaceEnv(num_envs=2),
        ...     StageIndicatorTransform({"grasped": "is_grasped", "placed": "is_placed"}))
        >>> rb = ReplayBuffer(storage=LazyTensorStorage(100), batch_size=6)
        >>> mixed = make_demo_replay(make_demos(3), env, rb, None,
        ...     StageRewardTransform(StageDiscriminator(12, 3)), batch_size=2)
        >>> len(mixed.demo_buffer), mixed.demo_buffer.sample().shape
        (92, torch.Size([2]))
    """
    if transform is None and ("next", "reward") not in demos.keys(include_nested=True):
        raise ValueError(
            "make_demo_replay: transform is None and the demos carry no ('next', 'reward'); "
            "demo rows need a sample-time reward (e.g. a StageRewardTransform), or the env's "
            "reward recorded with them (load_maniskill_demos(..., reward_mode=...))."
        )
    rows = demo_transitions(demos, env, keys, success_key=success_key)
    demo_buffer = ReplayBuffer(
        storage=LazyTensorStorage(rows.shape[0], device=replay_buffer.storage.device),
        batch_size=batch_size,
    )
    if transform is not None:
        demo_buffer.append_transform(transform)
    demo_buffer.extend(rows)
    return DemoMixedReplay(replay_buffer, demo_buffer)
