"""Retrain a learned reward's heads offline on a learning run's own stage buffers.

A diagnostic, not DrS: it asks whether a head's shape comes from the data it was
trained on. Head ``k`` is trained from scratch (binary cross-entropy, Adam 3e-4, batches
of 1024 success and 1024 failure rows, as in the learning loop) on the rows of the
checkpoint's stage buffers, then written into a copy of the artifact (the other heads
kept). Two ways to pick its positives:

- ``--positives drs`` (what DrS does): every row of ``B_{k+1..K}`` (the states of episodes
  that got past stage ``k``), against every row of ``B_{0..k}``;
- ``--positives next_stage``: only the rows of ``B_{k+1..K}`` that are themselves past
  stage ``k`` (read from the appended indicators, the observation's last ``K - 1``
  features), against the same negatives. Such rows are told apart by their indicator
  alone, so ``--mask-features`` (e.g. the indicators and any grasp flag of the
  observation) are zeroed in training and their first-layer weights zeroed in the
  written head: the head judges the physical state only. The last head (success) cannot
  be trained this way (success is not in the observation).

``recipes/results/pick_place/results.md`` ("Retraining the heads offline") used::

    OMP_NUM_THREADS=1 python recipes/retrain_heads.py <learning run>/reward.pt \\
        --stage-buffers <learning run>/checkpoints/checkpoint-000000750000 \\
        --heads 0 --positives drs --out reward_head0_drs.pt
    OMP_NUM_THREADS=1 python recipes/retrain_heads.py <learning run>/reward.pt \\
        --stage-buffers <learning run>/checkpoints/checkpoint-000000750000 \\
        --heads 0,1 --positives next_stage --mask-features 28,45,46 --out reward_next_stage.pt
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

import torch
import torch.nn.functional as F

from torchrl_drs.artifact import load_reward, save_reward
from torchrl_drs.modules import StageDiscriminator

POSITIVES = ("drs", "next_stage")
_LAYERS = ("weight1", "bias1", "weight2", "bias2")


def head_data(
    rows: list[torch.Tensor], k: int, positives: str = "drs"
) -> tuple[torch.Tensor, torch.Tensor]:
    """Head ``k``'s success and failure rows from the stage buffers ``B_0..B_K``.

    Examples:
        >>> ind = lambda *v: torch.tensor([[0.5, *v]])  # one feature, then 2 indicators
        >>> rows = [ind(0, 0), torch.cat([ind(0, 0), ind(1, 0)]), ind(1, 1), ind(1, 1)]
        >>> [t.shape[0] for t in head_data(rows, 0)]  # all of B_1..B_3 / B_0
        [4, 1]
        >>> [t.shape[0] for t in head_data(rows, 0, "next_stage")]  # B_1's stage-0 row dropped
        [3, 1]
    """
    if positives not in POSITIVES:
        raise ValueError(f"positives: expected one of {POSITIVES}, got {positives!r}.")
    n_stages = len(rows) - 1
    pos = torch.cat([r for r in rows[k + 1 :] if r.shape[0]])
    neg = torch.cat([r for r in rows[: k + 1] if r.shape[0]])
    if positives == "next_stage":
        if k >= n_stages - 1:
            raise ValueError(
                f"positives='next_stage' needs head k < K - 1 = {n_stages - 1} (success is not "
                f"in the observation), got head {k}."
            )
        pos = pos[pos[:, pos.shape[1] - (n_stages - 1) + k] > 0.5]
    return pos, neg


def train_head(
    disc: StageDiscriminator,
    k: int,
    pos: torch.Tensor,
    neg: torch.Tensor,
    steps: int,
    mask: Sequence[int] = (),
    batch: int = 1024,
) -> float:
    """Trains head ``k`` of ``disc`` in place; returns its last batch's accuracy.

    Examples:
        >>> _ = torch.manual_seed(0)
        >>> disc = StageDiscriminator(2, 1)
        >>> pos, neg = torch.randn(64, 2) + 2.0, torch.randn(64, 2) - 2.0
        >>> train_head(disc, 0, pos, neg, steps=200, batch=32) > 0.9
        True
    """
    mask = list(mask)
    opt = torch.optim.Adam(disc.parameters(), lr=3e-4)
    labels = torch.cat([torch.ones(batch), torch.zeros(batch)])
    for _ in range(steps):
        x = torch.cat(
            [pos[torch.randint(pos.shape[0], (batch,))], neg[torch.randint(neg.shape[0], (batch,))]]
        )
        if mask:
            x[:, mask] = 0.0
        logits = disc.logits(x)[:, k]
        loss = F.binary_cross_entropy_with_logits(logits, labels)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return float(((logits > 0).float() == labels).float().mean())


def main(argv: list[str] | None = None) -> None:
    from torchrl.checkpoint import Checkpoint

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("reward", help="the learning run's reward.pt (the heads not retrained)")
    parser.add_argument("--stage-buffers", required=True, help="a learning checkpoint folder")
    parser.add_argument("--heads", default="0", help="comma-separated head indices (default 0)")
    parser.add_argument("--positives", default="drs", choices=POSITIVES)
    parser.add_argument("--mask-features", default="", help="comma-separated feature indices")
    parser.add_argument("--steps", type=int, default=30000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    base, meta = load_reward(args.reward)
    rows = Checkpoint.read_component(args.stage_buffers, "stage_buffers")["rows"]
    if len(rows) != base.n_stages + 1:
        parser.error(f"{len(rows)} stage buffers for a reward of K={base.n_stages} stages")
    mask = [int(i) for i in args.mask_features.split(",") if i]
    state = base.state_dict()
    torch.manual_seed(args.seed)
    for k in (int(i) for i in args.heads.split(",")):
        pos, neg = head_data(rows, k, args.positives)
        disc = StageDiscriminator(base.obs_dim, base.n_stages, hidden=base.hidden)
        acc = train_head(disc, k, pos, neg, args.steps, mask)
        print(
            f"head {k}: {pos.shape[0]} success rows, {neg.shape[0]} failure rows; last batch accuracy {acc:.3f}"
        )
        new = disc.state_dict()
        for key in _LAYERS:
            state[key][k] = new[key][k]
        state["weight1"][k][:, mask] = 0.0  # the masked features have no say in the head
    out = StageDiscriminator(base.obs_dim, base.n_stages, hidden=base.hidden)
    out.load_state_dict(state)
    keep = {k: v for k, v in meta.items() if k not in ("obs_dim", "n_stages", "hidden", "versions")}
    keep["retrained"] = (
        f"heads {args.heads} offline ({args.steps} steps, positives {args.positives}, "
        f"masked {mask}) on {args.stage_buffers}"
    )
    print(f"wrote {save_reward(args.out, out, **keep)}")


if __name__ == "__main__":
    main()
