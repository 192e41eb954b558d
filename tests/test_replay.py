"""The agent's replay checkpoints hold the filled rows only, restore exactly, and read torchrl's."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers.checkpointers import TensorStorageCheckpointer

from torchrl_drs import StageDiscriminator, StageRewardTransform
from torchrl_drs.agents import SACAgent
from torchrl_drs.metrics import LoggingWindow
from torchrl_drs.replay import FilledRowsCheckpointer, filled_bytes, replay_keys
from torchrl_drs.trainer import RunState, store_batch, update_round

CAPACITY = 50_000


def _rb(checkpointer=None, capacity: int = CAPACITY) -> ReplayBuffer:
    checkpointer = FilledRowsCheckpointer() if checkpointer is None else checkpointer
    return ReplayBuffer(
        storage=LazyTensorStorage(capacity), batch_size=32, checkpointer=checkpointer
    )


def _rows(n: int, start: int = 0) -> TensorDict:
    x = torch.arange(start, start + n, dtype=torch.float32)
    return TensorDict(
        observation=x[:, None].expand(n, 6).clone(),
        next=TensorDict(observation=x[:, None].expand(n, 6) + 1, batch_size=[n]),
        action=torch.stack([x, -x], -1),
        batch_size=[n],
    )


def _disk_bytes(path: Path) -> int:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())


def _same_draws(a: ReplayBuffer, b: ReplayBuffer) -> None:
    torch.manual_seed(7)
    sa = a.sample()
    torch.manual_seed(7)
    sb = b.sample()
    assert (sa == sb).all()


def test_a_partly_filled_buffer_writes_its_rows_only_and_restores_exactly(tmp_path):
    rb = _rb()
    rb.extend(_rows(300))
    rb.dumps(tmp_path / "new")
    full = _rb(TensorStorageCheckpointer())
    full.extend(_rows(300))
    full.dumps(tmp_path / "torchrl")
    # torchrl's writes the whole preallocated capacity; ours 300 of 50k rows
    assert _disk_bytes(tmp_path / "new") * 50 < _disk_bytes(tmp_path / "torchrl")
    assert TensorDict.load_memmap(tmp_path / "new" / "storage").batch_size[0] == 300

    back = _rb()
    back.loads(tmp_path / "new")
    assert len(back) == 300 and back.storage.max_size == CAPACITY
    assert (back[:300] == rb[:300]).all()
    _same_draws(rb, back)
    # writing continues where it stopped
    rb.extend(_rows(10, 300))
    back.extend(_rows(10, 300))
    assert len(back) == 310 and (back[:310] == rb[:310]).all()


def test_a_wrapped_buffer_keeps_its_cursor_and_every_row(tmp_path):
    rb = _rb(capacity=100)
    rb.extend(_rows(130))  # wrapped: rows 100..129 overwrote 0..29
    rb.dumps(tmp_path)
    back = _rb(capacity=100)
    back.loads(tmp_path)
    assert len(back) == 100 and (back[:] == rb[:]).all()
    rb.extend(_rows(5, 130))
    back.extend(_rows(5, 130))  # the next write lands at the same place in both
    assert (back[:] == rb[:]).all() and back[30]["action"][0].item() == 130.0


def test_torchrls_full_size_checkpoint_is_read(tmp_path):
    full = _rb(TensorStorageCheckpointer())
    full.extend(_rows(300))
    full.dumps(tmp_path)
    back = _rb()
    back.loads(tmp_path)
    assert len(back) == 300 and (back[:300] == full[:300]).all()


def test_an_empty_buffer_round_trips(tmp_path):
    rb = _rb()
    rb.dumps(tmp_path)
    back = _rb()
    back.loads(tmp_path)
    assert len(back) == 0


def test_a_checkpoint_larger_than_the_storage_is_refused_with_the_fix(tmp_path):
    rb = _rb(capacity=100)
    rb.extend(_rows(80))
    rb.dumps(tmp_path)
    with pytest.raises(ValueError, match=r"80 saved rows do not fit .* capacity 50.*buffer_size"):
        _rb(capacity=50).loads(tmp_path)


def test_filled_bytes_counts_the_rows_held():
    s = LazyTensorStorage(1000)
    assert filled_bytes(s) == 0
    rb = ReplayBuffer(storage=s)
    rb.extend(_rows(10))
    per_row = 6 * 4 * 2 + 2 * 4
    assert filled_bytes(s) == 10 * per_row


def test_a_wrapped_buffer_is_refused_at_another_capacity(tmp_path):
    rb = _rb(capacity=10)
    rb.extend(_rows(13))  # wrapped: the cursor is at row 3 of 10
    rb.dumps(tmp_path)
    with pytest.raises(ValueError, match=r"had wrapped at its capacity 10 .* capacity 20"):
        _rb(capacity=20).loads(tmp_path)
    back = _rb(capacity=10)
    back.loads(tmp_path)
    assert (back[:] == rb[:]).all()


def test_multi_dimensional_storages_are_left_to_torchrl(tmp_path):
    rb = ReplayBuffer(storage=LazyTensorStorage(100, ndim=2), checkpointer=FilledRowsCheckpointer())
    rb.extend(TensorDict(x=torch.arange(28.0).reshape(14, 2), batch_size=[14, 2]))
    rb.dumps(tmp_path)
    back = ReplayBuffer(
        storage=LazyTensorStorage(100, ndim=2), checkpointer=FilledRowsCheckpointer()
    )
    back.loads(tmp_path)
    assert len(back) == len(rb) == 28


def _collector_batch(n: int, obs_dim: int = 3) -> TensorDict:
    """What a collector hands the trainer: the update's entries plus policy outputs and infos."""
    info = {"elapsed_steps": torch.zeros(n, 1), "is_grasped": torch.zeros(n, 1, dtype=torch.bool)}
    return TensorDict(
        observation=torch.randn(n, obs_dim),
        action=torch.rand(n, 2) * 2 - 1,
        loc=torch.zeros(n, 2),
        scale=torch.ones(n, 2),
        stage=torch.zeros(n, 1, dtype=torch.long),
        collector=TensorDict(traj_ids=torch.arange(n), batch_size=[n]),
        **info,
        next=TensorDict(
            observation=torch.randn(n, obs_dim),
            reward=torch.zeros(n, 1),
            done=torch.zeros(n, 1, dtype=torch.bool),
            terminated=torch.zeros(n, 1, dtype=torch.bool),
            truncated=torch.zeros(n, 1, dtype=torch.bool),
            stage=torch.ones(n, 1, dtype=torch.long),
            **info,
            batch_size=[n],
        ),
        batch_size=[n],
    )


def test_the_trainer_stores_only_what_the_update_and_the_sample_time_reward_read():
    agent = SACAgent(3, Bounded(-1.0, 1.0, shape=(2,)), hidden=8, depth=1)
    rb = ReplayBuffer(storage=LazyTensorStorage(64), batch_size=8)
    rb.append_transform(StageRewardTransform(StageDiscriminator(3, 2)))
    window = LoggingWindow(2, ["success"])
    store_batch(_collector_batch(16).reshape(2, 8), RunState(), agent, rb, window)
    stored = set(rb.storage._storage.keys(True, True))
    # the stage of the next state for the reward; not the root stage (unread) nor the
    # env's reward (the sample-time reward replaces it)
    assert stored == {
        "observation",
        "action",
        ("next", "observation"),
        ("next", "done"),
        ("next", "terminated"),
        ("next", "stage"),
    }
    update_round(agent, rb, 2, RunState(), window)  # the update finds all it reads
    assert torch.equal(rb.sample()["next", "reward"], torch.full((8, 1), -1.5))  # (3*1+0)/6-2


def test_a_buffer_saved_with_every_key_takes_the_trimmed_transitions_after_a_resume(tmp_path):
    full = _collector_batch(10)
    old = _rb(capacity=100)
    old.extend(full)  # a checkpoint from before the trimming: every entry stored
    old.dumps(tmp_path)
    resumed = _rb(capacity=100)
    resumed.loads(tmp_path)
    agent = SACAgent(3, Bounded(-1.0, 1.0, shape=(2,)), hidden=8, depth=1)
    keys = replay_keys(agent.loss, resumed)
    new = _collector_batch(10)
    resumed.extend(new.select(*keys, strict=False))
    assert len(resumed) == 20
    assert torch.equal(resumed[:10]["observation"], full["observation"])
    for key in keys:
        assert torch.equal(resumed[10:][key], new[key]), key
    agent.update(resumed.sample())  # the update finds what it reads in the old and new rows


def test_gather_storage_gives_torchrls_rows_and_falls_back_on_other_entries():
    """``GatherStorage.get`` of a 1-D index: torchrl's rows for every (nested) entry; else torchrl's get."""
    from tensordict import NonTensorData

    from torchrl_drs.replay import GatherStorage

    g = torch.Generator().manual_seed(0)
    rows = TensorDict(
        observation=torch.randn(40, 3, generator=g),
        action=torch.randint(0, 5, (40, 2), generator=g),
        next=TensorDict(
            observation=torch.randn(40, 3, generator=g),
            done=torch.rand(40, 1, generator=g) < 0.5,
            deep=TensorDict(x=torch.randn(40, 2, 2, generator=g), batch_size=[40]),
            batch_size=[40],
        ),
        batch_size=[40],
    )
    ours, stock = GatherStorage(100), LazyTensorStorage(100)
    for storage in (ours, stock):
        storage.set(torch.arange(40), rows)
    index = torch.randint(0, 40, (64,), generator=g)
    got, want = ours.get(index), stock.get(index)
    assert type(got) is TensorDict and got.batch_size == torch.Size([64])
    assert set(got.keys(True, True)) == set(want.keys(True, True))
    for key in want.keys(True, True):
        assert torch.equal(got[key], want[key]) and got[key].dtype == want[key].dtype, key
    with pytest.raises(IndexError):
        ours.get(torch.tensor([40]))  # past the filled rows
    # a non-tensor entry: torchrl's get, whose result this one equals
    tagged = rows.clone()
    tagged["tag"] = NonTensorData("demo", batch_size=[40])
    ours, stock = GatherStorage(100), LazyTensorStorage(100)
    for storage in (ours, stock):
        storage.set(torch.arange(40), tagged)
    got, want = ours.get(index), stock.get(index)
    assert got["tag"] == want["tag"]
    assert torch.equal(got["next", "deep", "x"], want["next", "deep", "x"])


def test_gather_storage_draws_torchrls_rows():
    """A replay buffer over ``GatherStorage`` samples the rows torchrl's storage does (global seed, own generator)."""
    from torchrl_drs.replay import GatherStorage

    data = _rows(300)
    for generator in (None, 7):
        buffers = []
        for storage in (GatherStorage(1000), LazyTensorStorage(1000)):
            rb = ReplayBuffer(storage=storage, batch_size=64)
            if generator is not None:
                rb.set_rng(torch.Generator().manual_seed(generator))
            rb.extend(data)
            buffers.append(rb)
        torch.manual_seed(3)
        ours = [buffers[0].sample() for _ in range(5)]
        torch.manual_seed(3)
        stock = [buffers[1].sample() for _ in range(5)]
        for a, b in zip(ours, stock, strict=True):
            assert torch.equal(a["observation"], b["observation"])
        assert not torch.equal(ours[0]["observation"], ours[1]["observation"])  # new draws
