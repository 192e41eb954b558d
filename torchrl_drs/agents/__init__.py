"""Agents (the paper architectures) built from torchrl parts."""

from torchrl_drs.agents.sac import SACAgent, TanhLogStd

__all__ = ["SACAgent", "TanhLogStd"]
