"""The SAC agent's options: a real update on random data, float32 and bf16 autocast."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded

from torchrl_drs.agents import SACAgent, make_agent


def random_transitions(n: int = 64) -> TensorDict:
    """``n`` random SAC transitions, 5 observation features and 2 actions (also used by test_disc_schedule)."""
    return TensorDict(
        observation=torch.randn(n, 5),
        action=torch.rand(n, 2) * 2 - 1,
        next=TensorDict(
            observation=torch.randn(n, 5),
            reward=torch.randn(n, 1),
            done=torch.zeros(n, 1, dtype=torch.bool),
            terminated=torch.zeros(n, 1, dtype=torch.bool),
            batch_size=[n],
        ),
        batch_size=[n],
    )


def _fit(autocast: str | None, steps: int = 300) -> tuple[float, float, SACAgent]:
    torch.manual_seed(0)
    agent = make_agent(
        {
            "agent": {
                "_target_": "torchrl_drs.agents.SACAgent",
                "hidden": 32,
                "depth": 2,
                "autocast": autocast,
            }
        },
        5,
        Bounded(-1.0, 1.0, shape=(2,)),
    )
    batch = random_transitions()
    first = float(agent.update(batch)["loss_qvalue"])
    for _ in range(steps):
        last = float(agent.update(batch)["loss_qvalue"])
    return first, last, agent


def test_bf16_autocast_update_keeps_float32_weights_and_learns_like_float32():
    first, last, agent = _fit("bf16")
    _, last32, _ = _fit(None)
    assert last < 0.8 * first  # the critics fit a fixed batch in bf16 too
    assert abs(last - last32) < 0.3 * last32, (last, last32)  # about as well as in float32
    params = list(agent.loss.qvalue_network_params.values(True, True))
    assert all(p.dtype == torch.float32 for p in params)


def test_autocast_choice_is_checked():
    with pytest.raises(ValueError, match="algo.agent.autocast"):
        SACAgent(5, Bounded(-1.0, 1.0, shape=(2,)), autocast="fp8")


class _NoSchedule:
    """Has a policy and an update, but not the rest of the interface."""

    policy = None

    def update(self, batch):
        return batch


def test_agents_satisfy_the_agent_protocol():
    from torchrl.data import OneHot

    from torchrl_drs.agents import Agent, DQNAgent

    assert isinstance(SACAgent(5, Bounded(-1.0, 1.0, shape=(2,)), hidden=8, depth=1), Agent)
    assert isinstance(DQNAgent(5, OneHot(3), hidden=8, depth=1), Agent)
    assert not isinstance(_NoSchedule(), Agent)


def test_make_agent_instantiates_the_config_target_with_the_env_sizes():
    from hydra import compose, initialize_config_module
    from torchrl.data import OneHot

    from torchrl_drs.agents import DQNAgent

    with initialize_config_module("torchrl_drs.conf", version_base=None):
        algo = compose("learn", overrides=["algo=dqn"]).algo
    agent = make_agent(algo, 13, OneHot(5), total_steps=10_000)
    assert isinstance(agent, DQNAgent)
    assert agent.eps_steps == 3000  # algo.eps_fraction=0.3 of total_steps (agent.eps_steps null)
    assert agent.qvalue.module[0].in_features == 13
    algo.agent.eps_steps = 50  # an explicit schedule wins over the fraction
    assert make_agent(algo, 13, OneHot(5), total_steps=10_000).eps_steps == 50


class _NotAnAgent:
    def __init__(self, observation_dim, action_spec, device="cpu"):
        self.policy = None


def test_make_agent_builds_project_agents_only(monkeypatch):
    import torchrl_drs.agents
    from torchrl_drs.config import ConfigError

    spec = Bounded(-1.0, 1.0, shape=(2,))
    with pytest.raises(ConfigError, match="algo.agent._target_.*Only the project's own classes"):
        make_agent({"agent": {"_target_": "os.system"}}, 5, spec)
    monkeypatch.setattr(torchrl_drs.agents, "NotAnAgent", _NotAnAgent, raising=False)
    with pytest.raises(TypeError, match="lacks the torchrl_drs.agents.Agent interface"):
        make_agent({"agent": {"_target_": "torchrl_drs.agents.NotAnAgent"}}, 5, spec)


def test_a_non_finite_sac_update_is_not_taken_on_the_cpu():
    """On the CPU the check is eager: the update raises before any step, nothing changes."""
    torch.manual_seed(0)
    agent = SACAgent(5, Bounded(-1.0, 1.0, shape=(2,)), hidden=16, depth=1)
    agent.update(random_transitions())
    before = {k: v.clone() for k, v in agent.loss.state_dict().items()}
    bad = random_transitions()
    bad["next", "reward"][3] = float("nan")
    with pytest.raises(
        FloatingPointError,
        match=r"SAC update: non-finite \['loss_qvalue'\] \(the step was not taken",
    ):
        agent.update(bad)
    after = agent.loss.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before)  # targets included
    agent.check_finite()  # nothing pending
    agent.update(random_transitions())
    assert not torch.equal(agent.loss.state_dict()["log_alpha"], before["log_alpha"])


def test_a_non_finite_sac_update_is_skipped_on_the_device_and_reported_by_check_finite():
    """The accelerator path (forced on the CPU): no host read per update, check_finite() raises once."""
    from torchrl_drs.objectives import NonFiniteSkip

    torch.manual_seed(0)
    agent = SACAgent(5, Bounded(-1.0, 1.0, shape=(2,)), hidden=16, depth=1)
    agent._guard = NonFiniteSkip(agent._guard.names, eager=False)  # what a GPU run does
    agent.update(random_transitions())
    agent.check_finite()  # finite so far
    before = {k: v.clone() for k, v in agent.loss.state_dict().items()}
    bad = random_transitions()
    bad["next", "reward"][3] = float("nan")
    agent.update(bad)  # does not raise: nothing is read back here
    after = agent.loss.state_dict()
    # online networks, entropy coefficient and Adam untouched; the targets move towards
    # the (unchanged) online weights as every soft update does
    moved = [k for k in before if not torch.equal(before[k], after[k])]
    assert moved and all("target" in k for k in moved), moved
    with pytest.raises(FloatingPointError, match=r"SAC update: non-finite \['loss_qvalue'"):
        agent.check_finite()
    agent.update(random_transitions())
    agent.check_finite()  # reported once; a finite update afterwards steps again
    assert not torch.equal(agent.loss.state_dict()["log_alpha"], before["log_alpha"])
