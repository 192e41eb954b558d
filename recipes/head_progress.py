"""What a learned reward's stage-0 head tracks along demos and trained agents' episodes.

For the pick-and-place family (ManiSkill's PickSingleYCB state layout: ``qpos`` at
0-8, ``tcp_to_obj_pos`` at 39-41), over every state at stage 0 (not grasped), the
Spearman rank correlation of head 0's reward term ``tanh(D_0(s'))`` with

- closeness to the episode's start pose, ``-|qpos - qpos(first next-state)|``;
- earliness in the episode, ``-t``;
- closeness of the gripper to the object, ``-|tcp_to_obj|`` (the progress a reward
  for "grasped" would be expected to follow);

and the share of those states where head 0 is at its floor (``tanh < -0.99``); over the
states at stage 1 (grasped, not placed), head 1's correlation with the object's
closeness to the goal, ``-|obj_to_goal_pos|``, and its floor share.

A head that shapes the approach correlates positively with the last; one that scores
"still near the start pose" highest correlates with the first two instead. The
numbers in ``recipes/results/pick_place/results.md`` ("What the frozen reward's head 0
tracks") are this script's output::

    OMP_NUM_THREADS=1 python recipes/head_progress.py <learning run>/reward.pt \\
        --demos demos_pick_place.h5 \\
        --agent <learning run>:pick_place_train --agent <dense reuse run>:pick_place_test

Each ``--agent RUN:TASK`` rolls ``--episodes`` greedy episodes of that run's agent
(:func:`torchrl_drs.inspection.agent_policy`) on the task's envs; ``TASK`` may carry
Hydra overrides after it (``--agent "RUN:pick_place_test objects=generated_sized"``). With ``--demos``,
``--stage-buffers <learning run>/checkpoints/<checkpoint>`` also reads that
checkpoint's stage buffers and prints the share of head 0's negatives (``B_0``) and
positives (``B_1..B_K``) near the start pose (``|qpos - q_rest|`` below the 90th
percentile over the demos' first three steps, ``q_rest`` the median of their first
states).
"""

from __future__ import annotations

import argparse

import torch

from torchrl_drs.artifact import load_reward
from torchrl_drs.builders import load_demos, make_env
from torchrl_drs.inspection import (
    EpisodeRewards,
    agent_policy,
    compose_task_config,
    rollout_episodes,
)
from torchrl_drs.modules import StageDiscriminator

QPOS, TCP_TO_OBJ, OBJ_TO_GOAL = slice(0, 9), slice(39, 42), slice(42, 45)


def spearman(a: torch.Tensor, b: torch.Tensor) -> float:
    """Spearman's rank correlation (ties broken by order; fine for continuous values).

    Examples:
        >>> round(spearman(torch.tensor([1.0, 2.0, 3.0]), torch.tensor([10.0, 20.0, 15.0])), 4)
        0.5
    """
    ra, rb = (x.argsort().argsort().float() for x in (a, b))
    ra, rb = ra - ra.mean(), rb - rb.mean()
    return float((ra * rb).sum() / (ra.norm() * rb.norm()))


def head0_correlations(
    disc: StageDiscriminator, obs: torch.Tensor, stage: torch.Tensor, valid: torch.Tensor
) -> str:
    """One line: head 0's correlations over the stage-0 states of padded episodes ``[E, T, D]``.

    Examples:
        >>> disc = StageDiscriminator(47, 3).mark_all_trained()
        >>> obs = torch.randn(2, 6, 47)
        >>> stage, valid = torch.zeros(2, 6, dtype=torch.long), torch.ones(2, 6, dtype=torch.bool)
        >>> head0_correlations(disc, obs, stage, valid).split(";")[0]
        '12 stage-0 states'
    """
    start = (obs[..., QPOS] - obs[:, :1, QPOS]).norm(dim=-1)
    step = torch.arange(obs.shape[1]).expand(obs.shape[:2]).float()
    at0 = valid & (stage == 0)
    with torch.no_grad():
        h0 = torch.tanh(disc.logits(obs[at0]))[:, 0]
    to_obj = obs[at0][:, TCP_TO_OBJ].norm(dim=-1)
    early, late = step[at0] <= 2, step[at0] >= 5
    line = (
        f"{int(at0.sum())} stage-0 states; corr(h0, -|qpos - qpos_0|) "
        f"{spearman(h0, -start[at0]):+.2f}, corr(h0, -t) {spearman(h0, -step[at0]):+.2f}, "
        f"corr(h0, -|tcp-obj|) {spearman(h0, -to_obj):+.2f}; mean h0 at steps 0-2 "
        f"{float(h0[early].mean()):+.2f}, at steps >= 5 {float(h0[late].mean()):+.2f}; "
        f"h0 at its floor on {float((h0 < -0.99).float().mean()):.2f}"
    )
    at1 = valid & (stage == 1)
    if int(at1.sum()) >= 2:
        with torch.no_grad():
            h1 = torch.tanh(disc.logits(obs[at1]))[:, 1]
        to_goal = obs[at1][:, OBJ_TO_GOAL].norm(dim=-1)
        line += (
            f"; {int(at1.sum())} stage-1 states: corr(h1, -|obj-goal|) "
            f"{spearman(h1, -to_goal):+.2f}, h1 at its floor on {float((h1 < -0.99).float().mean()):.2f}"
            f", |obj-goal| median {float(to_goal.median()):.3f} m"
        )
        line += head1_steps(disc, obs, stage, valid)
    return line


def head1_steps(
    disc: StageDiscriminator, obs: torch.Tensor, stage: torch.Tensor, valid: torch.Tensor
) -> str:
    """Head 1 along the agent's own moves: consecutive steps ``t, t+1`` both at stage 1.

    The rank correlation of the change in ``tanh D_1`` with the object's move toward the
    goal (``-(|obj-goal|_{t+1} - |obj-goal|_t)``), and the mean change in ``tanh D_1`` over
    the steps that moved the object at least 5 mm toward the goal and at least 5 mm away:
    whether the head's slope, where the agent actually goes, points toward the goal (a
    correlation over states pooled across episodes does not say that).

    Examples:
        >>> disc = StageDiscriminator(47, 3).mark_all_trained()
        >>> obs = torch.randn(2, 6, 47)
        >>> stage, valid = torch.ones(2, 6, dtype=torch.long), torch.ones(2, 6, dtype=torch.bool)
        >>> head1_steps(disc, obs, stage, valid).split(":")[0]
        '; 10 consecutive stage-1 steps'
    """
    pairs = valid[:, 1:] & valid[:, :-1] & (stage[:, 1:] == 1) & (stage[:, :-1] == 1)
    if int(pairs.sum()) < 2:
        return ""
    with torch.no_grad():
        h1 = torch.tanh(disc.logits(obs))[..., 1]
    dist = obs[..., OBJ_TO_GOAL].norm(dim=-1)
    dh, toward = (h1[:, 1:] - h1[:, :-1])[pairs], -(dist[:, 1:] - dist[:, :-1])[pairs]

    def mean_dh(mask: torch.Tensor) -> str:
        return f"{float(dh[mask].mean()):+.3f} ({int(mask.sum())})" if mask.any() else "- (0)"

    return (
        f"; {int(pairs.sum())} consecutive stage-1 steps: corr(dh1, object's move toward the "
        f"goal) {spearman(dh, toward):+.2f}, mean dh1 moving >= 5 mm toward "
        f"{mean_dh(toward >= 0.005)}, >= 5 mm away {mean_dh(toward <= -0.005)}"
    )


def near_start_shares(
    rows: list[torch.Tensor], demo_obs: torch.Tensor, demo_valid: torch.Tensor
) -> str:
    """One line: the share of each side of head 0's data near the demos' start pose.

    Args:
        rows: the stage buffers' rows ``B_0..B_K`` (next observations).
        demo_obs: padded demo episodes ``[E, T, D]``.
        demo_valid: bool ``[E, T]``, their real steps.

    Examples:
        >>> demo = torch.zeros(2, 4, 47); demo[:, 3:, :9] = 5.0  # starts at 0, then moves
        >>> rows = [torch.full((4, 47), 5.0), torch.zeros(2, 47), torch.zeros(0), torch.zeros(0)]
        >>> valid = torch.ones(2, 4, dtype=torch.bool)
        >>> print(near_start_shares(rows, demo, valid).split(";")[0])
        near the start pose: 0.000 of head 0's negatives (B_0, 4 rows)
    """
    rest = demo_obs[:, 0, QPOS].median(0).values
    first = (demo_obs[:, :3, QPOS] - rest).norm(dim=-1)
    radius = float(first[demo_valid[:, :3]].quantile(0.9))

    def near(x: torch.Tensor) -> float:
        return float(((x[:, QPOS] - rest).norm(dim=-1) < radius).float().mean())

    positives = torch.cat([r for r in rows[1:] if r.shape[0]])
    return (
        f"near the start pose: {near(rows[0]):.3f} of head 0's negatives (B_0, "
        f"{rows[0].shape[0]} rows); {near(positives):.3f} of its positives (B_1..B_K, "
        f"{positives.shape[0]} rows); radius {radius:.3f}"
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("reward", help="a pick-and-place reward artifact (reward.pt)")
    parser.add_argument("--demos", default=None, help="demos of the family (.h5 / .pt)")
    parser.add_argument(
        "--agent",
        action="append",
        default=[],
        help='RUN_DIR:TASK, repeatable; TASK may carry overrides: "RUN:pick_place_test objects=generated_sized"',
    )
    parser.add_argument(
        "--stage-buffers", default=None, help="a learning run's checkpoint folder (with --demos)"
    )
    parser.add_argument("--episodes", type=int, default=32)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    disc, meta = load_reward(args.reward)
    if meta.get("task_family") != "pick_place":
        parser.error(f"the reward's task family is {meta.get('task_family')!r}, not 'pick_place'")
    if args.demos:
        cfg = compose_task_config("pick_place_train")
        cfg.demos = args.demos
        demos = EpisodeRewards.from_demos(disc, load_demos(cfg, meta["obs_dim"]))
        print(
            f"demos {args.demos}: {head0_correlations(disc, demos.obs, demos.stage, demos.valid)}"
        )
        if args.stage_buffers:
            from torchrl.checkpoint import Checkpoint

            state = Checkpoint.read_component(args.stage_buffers, "stage_buffers")
            print(
                f"stage buffers {args.stage_buffers}: {near_start_shares(state['rows'], demos.obs, demos.valid)}"
            )
    elif args.stage_buffers:
        parser.error("--stage-buffers needs --demos (the start pose is read from them)")
    for spec in args.agent:
        run, _, task = spec.rpartition(":")
        if not run or not task.strip():
            parser.error(f"--agent: expected RUN_DIR:TASK, got {spec!r}")
        name, *overrides = task.split()  # e.g. "pick_place_test objects=generated_sized"
        cfg = compose_task_config(name, overrides)
        env = make_env(cfg, min(args.episodes, 16), seed=args.seed)
        try:
            torch.manual_seed(args.seed)
            policy = agent_policy(run, "pick_place")(env)
            obs, stage, valid = rollout_episodes(env, policy, args.episodes, int(cfg.task.horizon))
        finally:
            env.close()
        success = float((stage == disc.n_stages).any(1).float().mean())
        print(
            f"agent {run} on {task} ({args.episodes} greedy episodes, success {success:.2f}): "
            f"{head0_correlations(disc, obs, stage, valid)}"
        )


if __name__ == "__main__":
    main()
