"""``reward.disc.every``: the discriminator steps after every n-th agent update of the run (the reference's --disc-frequency)."""

from __future__ import annotations

import pytest
import torch
from hydra import compose, initialize_config_module
from omegaconf import OmegaConf
from tensordict import TensorDict
from test_agents import random_transitions
from torchrl.checkpoint import Checkpoint
from torchrl.data import Bounded, LazyTensorStorage, ReplayBuffer

from torchrl_drs import DiscriminatorLoss, HeadEarlyStop, StageBuffers, StageDiscriminator
from torchrl_drs.agents import SACAgent
from torchrl_drs.builders import RewardLearning, make_reward_learning
from torchrl_drs.config import ConfigError, validate_config
from torchrl_drs.gail import GAILDiscriminator
from torchrl_drs.metrics import LoggingWindow
from torchrl_drs.rundir import find_intact_checkpoint
from torchrl_drs.trainer import RunState, train, update_round


def _learning(every: int):
    """A one-head learning phase whose head has success (demo) and failure rows from the start."""
    cfg = OmegaConf.create(
        {
            "phase": "learn",
            "total_steps": 1000,
            "reward": {
                "formulation": "drs",
                "disc": {
                    "lr": 3e-4,
                    "batch_size": 16,
                    "every": every,
                    "threshold": 0.95,
                    "min_episodes": 20,
                    "capacity": 100,
                },
            },
        }
    )
    disc = StageDiscriminator(3, 1)
    learning = make_reward_learning(cfg, disc, torch.device("cpu"))
    learning.buffers.add_demos(
        TensorDict(next=TensorDict(observation=torch.ones(8, 3)), batch_size=[8])
    )
    episode = TensorDict(  # one failed episode of 4 steps: B_0
        next=TensorDict(
            observation=-torch.ones(4, 3),
            stage=torch.zeros(4, 1, dtype=torch.long),
            done=torch.tensor([[False], [False], [False], [True]]),
            batch_size=[4],
        ),
        batch_size=[4],
    )
    learning.route(episode)
    return disc, learning


def _replay() -> ReplayBuffer:
    rb = ReplayBuffer(storage=LazyTensorStorage(32), batch_size=8)
    rb.extend(random_transitions(32))
    return rb


def _disc_steps(learning) -> int:
    """Adam's step count of the (one) head: how many discriminator steps moved it."""
    steps = {int(s["step"]) for s in learning.optimizer.state.values()}
    assert len(steps) <= 1, steps  # all of one head's parameters step together
    return steps.pop() if steps else 0


@pytest.mark.parametrize(("every", "rounds"), [(1, (3, 5)), (3, (4, 4, 1)), (4, (2, 1, 6))])
def test_update_round_steps_the_discriminator_after_updates_every_2every_of_the_run(every, rounds):
    torch.manual_seed(0)
    disc, learning = _learning(every)
    agent = SACAgent(5, Bounded(-1.0, 1.0, shape=(2,)), hidden=8, depth=1)
    rb, state, window = _replay(), RunState(), LoggingWindow(1, ["success"])
    expected = 0
    for n in rounds:  # rounds of different sizes: the count runs across them
        first = state.updates + 1
        update_round(agent, rb, n, state, window, learning)
        # the reference: global_update += 1; if global_update % disc_frequency == 0: step
        expected += sum(1 for u in range(first, state.updates + 1) if u % every == 0)
        assert _disc_steps(learning) == expected
        assert len(window.values.get("disc/accuracy_head0", [])) == expected
    assert state.updates == sum(rounds)
    assert expected == sum(rounds) // every


def _compose(*overrides: str):
    with initialize_config_module("torchrl_drs.conf", version_base=None):
        return compose("learn", overrides=list(overrides))


def test_the_default_is_one_step_per_update_and_the_key_reaches_the_learning_phase():
    cfg = _compose("task=point_pick_place_train", "algo=sac_cpu", "reward=drs")
    assert cfg.reward.disc.every == 1  # the paper's table 1 and the reference's default
    disc = StageDiscriminator(12, 2)
    assert make_reward_learning(cfg, disc, torch.device("cpu")).every == 1
    cfg = _compose(
        "task=point_pick_place_train", "algo=sac_cpu", "reward=drs", "reward.disc.every=4"
    )
    assert make_reward_learning(cfg, disc, torch.device("cpu")).every == 4
    gail = _compose("task=point_pick_place_train", "algo=sac_cpu", "reward=gail_stages")
    gail.reward.disc.every = 3  # the GAIL baseline's discriminator takes the same schedule
    learning = make_reward_learning(gail, GAILDiscriminator(12, 2), torch.device("cpu"))
    assert type(learning).__name__ == "GAILLearning" and learning.every == 3


@pytest.mark.parametrize(
    ("override", "key", "shown"),
    [
        ("reward.disc.every=0", "reward.disc.every", "got 0"),
        ("reward.disc.every=1.5", "reward.disc.every", "got 1.5"),
        ("reward.disc.every=two", "reward.disc.every", "got 'two'"),
        ("reward.disc.batch_size=-8", "reward.disc.batch_size", "got -8"),
        ("reward.disc.min_episodes=0", "reward.disc.min_episodes", "got 0"),
        ("reward.disc.lr=0", "reward.disc.lr", "got 0"),
        ("reward.disc.threshold=1.5", "reward.disc.threshold", "got 1.5"),
    ],
)
def test_a_bad_discriminator_setting_is_refused_naming_the_key(override, key, shown):
    cfg = _compose("task=point_pick_place_train", "algo=sac_cpu", "reward=drs", override)
    with pytest.raises(ConfigError) as err:
        validate_config(cfg)
    assert f"config key {key!r}" in str(err.value) and shown in str(err.value)


def test_the_shipped_configs_pass_the_discriminator_checks():
    for reward in ("drs", "one_stage", "sum_tanh", "gail_stages", "sparse", "dense"):
        demos = [f"demos={__file__}"] if reward == "gail_stages" else []  # any existing file
        validate_config(
            _compose("task=point_pick_place_train", "algo=sac_cpu", f"reward={reward}", *demos)
        )


def _learning_run(tmp_path, every: int) -> tuple[int, int]:
    """A tiny real learning run (SAC on the point task, scripted demos); (agent updates, disc steps)."""
    from torchrl_drs.envs.toy.point_pick_place import make_demos

    demos = tmp_path / "demos.pt"
    torch.save(make_demos(20).to_dict(), demos)
    cfg = _compose(
        "task=point_pick_place_train",
        "algo=sac_cpu",
        "reward=drs",
        f"demos={demos}",
        f"reward.disc.every={every}",
        "reward.disc.batch_size=64",
        "algo.collector.num_envs=32",
        "algo.collector.train_every=32",
        "algo.collector.learning_starts=512",
        "algo.utd=0.25",
        "task.env.max_steps=10",  # episodes end from step 320 on: every head has data early
        "total_steps=3200",
        "log_every=640",
        "eval.every=0",
        "checkpoint.every=3200",
        "progress=false",
    )
    run_dir = tmp_path / f"every{every}"
    train(cfg, run_dir)
    ckpt = find_intact_checkpoint(run_dir / "checkpoints")
    updates = int(Checkpoint.read_component(ckpt, "run_state")["updates"])
    opt = Checkpoint.read_component(ckpt, "disc_optimizer")
    steps = max(int(s["step"]) for s in opt["state"].values())  # the head that stepped most
    return updates, steps


def test_a_learning_run_takes_a_quarter_of_the_discriminator_steps_at_every_4(tmp_path):
    updates_1, steps_1 = _learning_run(tmp_path, 1)
    updates_4, steps_4 = _learning_run(tmp_path, 4)
    assert updates_1 == updates_4 > 0  # the agent's schedule is unchanged
    # a head has data from the first update on (demos, 10-step episodes): exact counts
    assert steps_1 == updates_1
    assert steps_4 == updates_4 // 4


def test_a_learning_phase_built_by_hand_refuses_a_schedule_of_zero():
    disc = StageDiscriminator(3, 1)
    with pytest.raises(ValueError, match=r"RewardLearning: every .* got 0"):
        RewardLearning(
            disc,
            StageBuffers(1),
            DiscriminatorLoss(disc),
            torch.optim.Adam(disc.parameters()),
            HeadEarlyStop(1),
            batch_size=4,
            every=0,
        )
