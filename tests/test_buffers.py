from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from torchrl_drs import StageBuffers, proportional_counts


def batch(stages, dones, start=0):
    """Collector-like output [N, T]; observation = a unique id per step: start + 100 * env + t."""
    stage = torch.as_tensor(stages)
    done = torch.as_tensor(dones, dtype=torch.bool)
    if stage.ndim == 1:
        stage, done = stage[None], done[None]
    n, t = stage.shape
    ids = start + 100 * torch.arange(n)[:, None] + torch.arange(t)[None, :]
    return TensorDict(
        next=TensorDict(
            observation=ids.float().unsqueeze(-1),
            stage=stage.unsqueeze(-1),
            done=done.unsqueeze(-1),
            batch_size=[n, t],
        ),
        batch_size=[n, t],
    )


def rows(buffers, j):
    b = buffers._buffers[j]
    return sorted(b.storage[: len(b)]["observation"].squeeze(-1).long().tolist()) if len(b) else []


def test_success_goes_whole_to_top_buffer():
    buffers = StageBuffers(n_stages=2)
    highest = buffers.extend(batch([0, 1, 1, 0, 2], [0, 0, 0, 0, 1]).squeeze(0))  # [T] input
    assert highest.tolist() == [2]
    assert buffers.sizes == [0, 0, 5]
    assert rows(buffers, 2) == [0, 1, 2, 3, 4]


def test_failure_truncated_after_last_step_of_highest_stage():
    buffers = StageBuffers(n_stages=3)
    #          t: 0  1  2  3  4  5  6
    buffers.extend(batch([0, 2, 1, 2, 1, 0, 0], [0, 0, 0, 0, 0, 0, 1]))
    assert buffers.sizes == [0, 0, 4, 0]
    assert rows(buffers, 2) == [0, 1, 2, 3]
    # an episode that never leaves stage 0 goes whole to B_0
    buffers.extend(batch([0, 0, 0], [0, 0, 1], start=1000))
    assert rows(buffers, 0) == [1000, 1001, 1002]


def test_episode_spanning_batches_and_envs_ending_at_different_steps():
    buffers = StageBuffers(n_stages=1)
    # env 0: episode A = t0..t4 (ends in the 2nd batch, fails), then B starts
    # env 1: episode C = t0..t1 (success), D = t2..t5 (success, ends in 2nd batch)
    first = batch([[0, 0, 0], [0, 1, 0]], [[0, 0, 0], [0, 1, 0]])
    highest = buffers.extend(first)
    assert highest.tolist() == [1]
    assert buffers.sizes == [0, 2]
    assert rows(buffers, 1) == [100, 101]
    assert buffers.n_pending == 4  # env 0: t0..t2, env 1: t2
    second = batch([[0, 0, 0], [0, 0, 1]], [[0, 1, 0], [0, 0, 1]], start=3)
    highest = buffers.extend(second)
    assert sorted(highest.tolist()) == [0, 1]
    # env 0 episode A: steps 0,1,2 (batch 1) + 3,4 (batch 2), all stage 0 -> B_0 whole
    assert rows(buffers, 0) == [0, 1, 2, 3, 4]
    # env 1 episode D: step 2 (id 102) + steps id 103, 104, 105 -> success -> B_1
    assert rows(buffers, 1) == [100, 101, 102, 103, 104, 105]
    assert buffers.n_pending == 1  # env 0's new episode (id 5)
    with pytest.raises(ValueError, match="got 3 envs, earlier calls had 2"):
        buffers.extend(batch([[0], [0], [0]], [[0], [0], [0]]))


def test_failure_tail_across_batches():
    buffers = StageBuffers(n_stages=2)
    buffers.extend(batch([0, 1, 1], [0, 0, 0]))
    buffers.extend(batch([0, 0, 0], [0, 0, 1], start=3))
    assert rows(buffers, 1) == [0, 1, 2]
    assert buffers.sizes == [0, 3, 0]


def test_demos_and_exact_proportional_counts():
    buffers = StageBuffers(n_stages=2)
    buffers.extend(batch([0] * 10, [0] * 9 + [1]))  # B_0: 10 rows
    buffers.extend(batch([1] * 30, [0] * 29 + [1], start=100))  # B_1: 30 rows
    demos = TensorDict(next=TensorDict(observation=torch.full((20, 1), -1.0)), batch_size=[20])
    assert buffers.add_demos(demos) == 20  # B_2: 20 rows
    assert buffers.sizes == [10, 30, 20]

    def origin(obs):
        v = obs.squeeze(-1)
        return [int((v < 0).sum()), int(((v >= 0) & (v < 100)).sum()), int((v >= 100).sum())]

    # head 0: failure from B_0 only, success from B_1 (30) and B_2 (20) -> 60 : 40
    assert origin(buffers.sample_success(0, 100)["observation"]) == [40, 0, 60]
    assert origin(buffers.sample_failure(0, 7)["observation"]) == [0, 7, 0]
    # head 1: failure from B_0 (10) and B_1 (30) -> 1 : 3
    assert origin(buffers.sample_failure(1, 8)["observation"]) == [0, 2, 6]
    assert origin(buffers.sample_success(1, 8)["observation"]) == [8, 0, 0]
    assert proportional_counts([10, 30], 3) == [1, 2]
    assert sum(proportional_counts([7, 13, 1], 1000)) == 1000


def test_empty_buffers_are_reported_not_crashed():
    buffers = StageBuffers(n_stages=2)
    with pytest.raises(RuntimeError, match="all buffers are empty"):
        buffers.sample(4)
    buffers.extend(batch([0, 0], [0, 1]))
    assert buffers.has_data().tolist() == [False, False]
    with pytest.raises(RuntimeError, match="no success data for head 0"):
        buffers.sample_success(0, 4)
    out = buffers.sample(4)
    assert out.batch_size == (2, 4)
    assert out["has_data"].tolist() == [[False] * 4, [False] * 4]
    buffers.extend(batch([1, 1], [0, 1]))
    assert buffers.has_data().tolist() == [True, False]


def test_bad_input_is_clear():
    buffers = StageBuffers(n_stages=1)
    with pytest.raises(KeyError, match="'next', 'done'"):
        td = batch([0], [1])
        del td["next", "done"]
        buffers.extend(td)
    with pytest.raises(ValueError, match=r"stage values must be in 0..1"):
        buffers.extend(batch([2], [1]))


def test_state_dict_roundtrip_continues_pending_episode(tmp_path):
    a = StageBuffers(n_stages=1, capacity=8)
    a.extend(batch([[0, 1], [0, 0]], [[0, 1], [0, 0]]))
    path = tmp_path / "b.pt"
    torch.save(a.state_dict(), path)
    b = StageBuffers(n_stages=1)
    b.load_state_dict(torch.load(path, weights_only=True))
    assert b.sizes == a.sizes == [0, 2] and b.n_pending == 2 and b.capacity == 8
    rest = batch([[0], [0]], [[0], [1]], start=2)
    a.extend(rest)
    b.extend(rest)
    assert rows(a, 0) == rows(b, 0) == [100, 101, 102]
    # capacity wraps around
    b.extend(batch([[1] * 8, [0] * 8], [[0] * 7 + [1], [0] * 8], start=10))
    assert b.sizes[1] == 8


def _filled(n_stages=3):
    """Buffers with rows in B_0..B_K of distinct origins (observation // 1000 = buffer)."""
    buffers = StageBuffers(n_stages=n_stages)
    for j in range(n_stages + 1):
        sizes = 5 + 7 * j
        buffers.extend(batch([j] * sizes, [0] * (sizes - 1) + [1], start=1000 * j))
    return buffers


def test_sample_draws_what_sample_success_and_failure_draw():
    # StageBuffers.sample gathers straight from the storages in one concatenation; it
    # must draw the very rows that sample_success(k) then sample_failure(k) draw, head
    # after head, with the same random numbers.
    buffers = _filled()
    buffers.extend(batch([0, 0, 0], [0, 0, 0], start=9000))  # pending rows change nothing
    torch.manual_seed(0)
    out = buffers.sample(50)
    torch.manual_seed(0)
    for k in range(3):
        assert torch.equal(
            out["success", "observation"][k], buffers.sample_success(k, 50)["observation"]
        )
        assert torch.equal(
            out["failure", "observation"][k], buffers.sample_failure(k, 50)["observation"]
        )
    assert out.batch_size == torch.Size([3, 50]) and bool(out["has_data"].all())
    origin = (out["success", "observation"].squeeze(-1) // 1000).long()
    assert all(bool((origin[k] > k).all()) for k in range(3))  # success of head k: B_{k+1..K}
    origin = (out["failure", "observation"].squeeze(-1) // 1000).long()
    assert all(bool((origin[k] <= k).all()) for k in range(3))  # failure of head k: B_{0..k}
    # a precomputed has_data gives the same batch
    torch.manual_seed(1)
    a = buffers.sample(8)
    torch.manual_seed(1)
    b = buffers.sample(8, has_data=buffers.has_data())
    assert torch.equal(a["success", "observation"], b["success", "observation"])


def test_rows_wait_across_calls_without_an_end_and_route_as_one_call():
    # Calls in which no episode ends only queue their rows; the routing when one ends
    # is that of the same steps given in one call.
    stages = [[0, 1, 1, 0, 2, 0], [1, 0, 0, 3, 3, 3]]
    dones = [[0, 0, 0, 0, 0, 1], [0, 0, 0, 0, 0, 1]]
    whole = StageBuffers(n_stages=3)
    whole.extend(batch(stages, dones))
    split = StageBuffers(n_stages=3)
    for t in range(6):
        split.extend(batch([[s[t]] for s in stages], [[d[t]] for d in dones], start=t))
        assert split.n_pending == (2 * (t + 1) if t < 5 else 0)
    assert split.sizes == whole.sizes
    assert [rows(split, j) for j in range(4)] == [rows(whole, j) for j in range(4)]


def test_queued_rows_are_copies_of_the_callers_batch():
    buffers = StageBuffers(n_stages=1)
    td = batch([0, 0], [0, 0])
    buffers.extend(td)
    td["next", "observation"].fill_(-5.0)  # a collector may reuse its output buffer
    buffers.extend(batch([0], [1], start=2))
    assert rows(buffers, 0) == [0, 1, 2]


def test_a_full_top_buffer_says_when_successes_start_overwriting_the_demos(tmp_path):
    buffers = StageBuffers(n_stages=1, capacity=10)
    buffers.add_demos(TensorDict(next=TensorDict(observation=torch.ones(6, 2)), batch_size=[6]))

    def success(n: int) -> TensorDict:  # one successful episode of n steps
        return TensorDict(
            next=TensorDict(
                observation=torch.zeros(n, 2),
                stage=torch.ones(n, 1, dtype=torch.long),
                done=torch.arange(n).eq(n - 1).unsqueeze(-1),
            ),
            batch_size=[n],
        )

    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        buffers.extend(success(4))  # 10 rows: full, nothing overwritten yet
    with pytest.warns(RuntimeWarning, match=r"B_1 is full \(capacity 10 rows\).*\(3 of 6 so far\)"):
        buffers.extend(success(3))
    # the counters survive a checkpoint: a resumed run knows where the demos were
    again = StageBuffers(n_stages=1, capacity=10)
    again.load_state_dict(buffers.state_dict())
    with pytest.warns(RuntimeWarning, match=r"\(4 of 6 so far\)"):
        again.extend(success(1))
