from __future__ import annotations

import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st
from tensordict import TensorDict
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs
from walk_env import WalkEnv

from torchrl_drs import StageIndicatorTransform, monotone_indicators, stage_index


def test_monotone_closure_examples():
    ind = torch.tensor(
        [
            [False, False, False],
            [False, False, True],
            [False, True, False],
            [True, False, True],
            [True, True, True],
        ]
    )
    expected = torch.tensor(
        [
            [False, False, False],
            [True, True, True],
            [True, True, False],
            [True, True, True],
            [True, True, True],
        ]
    )
    assert torch.equal(monotone_indicators(ind), expected)
    assert stage_index(ind).tolist() == [0, 3, 2, 3, 3]


@given(st.lists(st.lists(st.booleans(), min_size=1, max_size=4), min_size=1, max_size=20))
def test_monotone_matches_reference_loop(rows):
    width = len(rows[0])
    rows = [r[:width] + [False] * (width - len(r)) for r in rows]
    ind = torch.tensor(rows)
    ref = ind.clone()
    for j in range(width - 1, 0, -1):  # the reference: ind[j-1] |= ind[j], last to first
        ref[:, j - 1] |= ref[:, j]
    assert torch.equal(monotone_indicators(ind), ref)
    assert torch.equal(stage_index(ind), ref.sum(-1))


def test_transform_on_tensordict_keys_and_callables():
    t = StageIndicatorTransform(
        {"grasped": "is_grasped", "placed": lambda td: td["dist"] < 0.1},
    )
    td = TensorDict(
        observation=torch.zeros(4, 3),
        is_grasped=torch.tensor([[0], [1], [0], [1]]),  # numeric, [B, 1]
        dist=torch.tensor([1.0, 1.0, 0.0, 0.0]),
        success=torch.tensor([False, False, False, True]),
        batch_size=[4],
    )
    out = t(td)
    assert out["stage"].shape == (4, 1) and out["stage"].dtype == torch.long
    assert out["stage"].squeeze(-1).tolist() == [0, 1, 2, 3]
    assert out["observation"].shape == (4, 5)
    assert out["observation"][:, 3:].tolist() == [[0, 0], [1, 0], [1, 1], [1, 1]]
    assert t.n_stages == 3 and t.indicator_names == ["grasped", "placed"]


def test_transform_errors_name_the_key():
    t = StageIndicatorTransform({"grasped": "is_grasped"})
    td = TensorDict(
        observation=torch.zeros(2, 3), success=torch.zeros(2, dtype=torch.bool), batch_size=[2]
    )
    with pytest.raises(KeyError, match="is_grasped"):
        t(td)
    td["is_grasped"] = torch.zeros(2, 3)
    with pytest.raises(ValueError, match="grasped.*shape"):
        t(td)
    with pytest.raises(TypeError, match="indicator 'x'"):
        StageIndicatorTransform({"x": 3})


def test_transform_on_env_specs_reset_and_rollout():
    env = TransformedEnv(WalkEnv(num_envs=3), StageIndicatorTransform({"passed_a": "passed_a"}))
    check_env_specs(env)
    assert env.observation_spec["observation"].shape == (3, 3)
    assert env.observation_spec["stage"].space.high.max() == 2
    td = env.reset()
    assert td["stage"].squeeze(-1).tolist() == [0, 0, 0]
    assert td["observation"].shape == (3, 3)
    roll = env.rollout(
        12, policy=lambda td: td.set("action", torch.ones(3, 1)), break_when_any_done=False
    )
    stage = roll["next", "stage"][0].squeeze(-1)
    # position 0.25 * t: > 1 from t = 5 (index 4), > 2 from t = 9 (index 8): success, reset.
    assert stage[:4].tolist() == [0, 0, 0, 0]
    assert stage[4:8].tolist() == [1, 1, 1, 1]
    assert stage[8].item() == 2
    assert torch.equal(roll["next", "observation"][0, :, 2], (stage >= 1).float())
    assert bool(roll["next", "done"][0, 8])
    assert roll["stage"][0, 9].item() == 0  # the root after the reset
