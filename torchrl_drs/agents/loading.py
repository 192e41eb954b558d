"""A trained agent read back from a run directory, for acting (demos, inspection)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf

__all__ = ["load_agent"]


def load_agent(
    run_dir: str | os.PathLike, device: str | torch.device = "cpu"
) -> tuple[Any, DictConfig]:
    """The agent of a run's newest intact checkpoint, and the run's config.

    Reads only what acting needs: the run's config and the agent's own checkpoint
    components (networks, targets, entropy coefficient; the optimizers are skipped),
    through torchrl's :meth:`~torchrl.checkpoint.Checkpoint.read_component` (tensors
    only, no pickles). The env of the run's task is built once, with one env, for its
    observation size and action spec, then closed.

    Args:
        run_dir: a ``drs-learn`` / ``drs-reuse`` run directory (it holds
            ``checkpoints/``; a finished run's last checkpoint is at its final step).
        device: where the networks go. Defaults to the CPU.

    Returns:
        ``(agent, cfg)``: an :class:`~torchrl_drs.agents.Agent` (use ``agent.policy``
        under ``ExplorationType.DETERMINISTIC`` for its greedy action) and the config
        the run was started with.

    Raises:
        FileNotFoundError: ``run_dir`` has no checkpoint.

    Examples:
        >>> agent, cfg = load_agent("outputs/reuse/2026-01-01/12-00-00")  # doctest: +SKIP
        >>> cfg.task.name  # doctest: +SKIP
        'pick_cube'
    """
    from torchrl.checkpoint import Checkpoint

    from torchrl_drs.agents import make_agent
    from torchrl_drs.builders import make_env, observation_dim
    from torchrl_drs.rundir import find_intact_checkpoint

    run_dir = Path(run_dir)
    ckpt = find_intact_checkpoint(run_dir / "checkpoints")
    if ckpt is None:
        raise FileNotFoundError(
            f"{run_dir}: no checkpoint under {run_dir / 'checkpoints'}, so no trained agent to "
            "read. Fix: pass the directory of a drs-learn / drs-reuse run that saved one "
            "(every run checkpoints at its end and every checkpoint.every env steps)."
        )
    cfg = OmegaConf.create(Checkpoint.read_component(ckpt, "config"))
    env = make_env(cfg, 1, seed=int(cfg.seed))
    try:
        agent = make_agent(
            cfg.algo, observation_dim(env), env.action_spec_unbatched, device, cfg.total_steps
        )
    finally:
        env.close()
    for name, component in agent.checkpoint_components().items():
        if "optim" in name:  # not needed to act
            continue
        component.load_state_dict(Checkpoint.read_component(ckpt, name, map_location=device))
    return agent, cfg
