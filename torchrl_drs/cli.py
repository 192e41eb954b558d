"""Console commands: ``drs-learn``, ``drs-reuse``, ``drs-compare`` (Hydra apps over the installed configs), ``drs-demos``, ``drs-inspect``.

The configs live in the repository's ``conf/`` and are installed with the
package as ``torchrl_drs.conf``, so the commands find them after a plain
``pip install .`` too. ``recipes/learn_reward.py`` and ``recipes/reuse_reward.py``
are the same apps reading ``conf/`` directly.

Examples:
    >>> from torchrl_drs.cli import CONFIG_PATH
    >>> CONFIG_PATH
    'pkg://torchrl_drs.conf'
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from typing import Any

import hydra
from omegaconf import DictConfig

CONFIG_PATH = "pkg://torchrl_drs.conf"


def run(cfg: DictConfig) -> float:
    """Trains one phase; returns the final evaluation success rate (NaN without evaluation).

    The Hydra task function of ``drs-learn`` and ``drs-reuse``; a config that cannot
    work is refused before anything is built.

    Examples:
        >>> from torchrl_drs.comparison import compose_phase
        >>> cfg = compose_phase("learn", ["task=navigation_train", "algo=dqn", "total_steps=2000"])
        >>> run(cfg)  # doctest: +SKIP
        0.5
        >>> run(compose_phase("learn", ["task=navigation_train", "algo=dqn", "total_steps=0"]))
        Traceback (most recent call last):
        ...
        torchrl_drs.config.ConfigError: config key 'total_steps': expected a positive integer, got 0.
    """
    from torchrl_drs.trainer import train

    return float(train(cfg).get("eval/success_rate", float("nan")))


def exit_on_moved_keys(argv: Sequence[str]) -> None:
    """Exits with the new key's name when a command-line override names a moved config key.

    Hydra would refuse the override too (the key is gone), without saying where it went.

    Examples:
        >>> exit_on_moved_keys(["task=navigation_train"])
        >>> exit_on_moved_keys(["algo.num_envs=8"])
        Traceback (most recent call last):
        ...
        SystemExit: error: config key 'algo.num_envs': expected no value (the key moved to 'algo.collector.num_envs'), got '8'. Set `algo.collector.num_envs=8` instead (conf/algo/ groups the keys by concern).
    """
    from torchrl_drs.config import ConfigError, check_overrides

    try:
        check_overrides(argv)
    except ConfigError as err:
        sys.exit(f"error: {err}")


def _app(config_name: str) -> Callable[[], Any]:
    app = hydra.main(version_base=None, config_path=CONFIG_PATH, config_name=config_name)(run)

    def main() -> Any:
        exit_on_moved_keys(sys.argv[1:])
        return app()

    main.__doc__ = f"``drs-{config_name}``: the Hydra app over ``conf/{config_name}.yaml``."
    return main


learn = _app("learn")
reuse = _app("reuse")


def _compare_job(cfg: DictConfig) -> dict[str, float]:
    from torchrl_drs.comparison import run_comparison_job

    return run_comparison_job(cfg)


_compare_app = hydra.main(version_base=None, config_path=CONFIG_PATH, config_name="compare")(
    _compare_job
)


def compare() -> Any:
    """``drs-compare``: the comparison sweep over ``conf/compare.yaml`` (:mod:`torchrl_drs.comparison`).

    Reads its overrides from the command line (``sys.argv``); an override of a moved
    config key exits with the key's new name before Hydra starts.

    Examples:
        >>> import sys
        >>> from unittest import mock
        >>> argv = ["drs-compare", "experiment=navigation", "rewards=drs,sparse", "seed=0,1"]
        >>> with mock.patch.object(sys, "argv", argv):
        ...     compare()  # doctest: +SKIP
        >>> with mock.patch.object(sys, "argv", ["drs-compare", "algo.num_envs=8"]):
        ...     compare()
        Traceback (most recent call last):
        ...
        SystemExit: error: config key 'algo.num_envs': expected no value (the key moved to 'algo.collector.num_envs'), got '8'. Set `algo.collector.num_envs=8` instead (conf/algo/ groups the keys by concern).
    """
    exit_on_moved_keys(sys.argv[1:])
    # always a sweep (conf/compare.yaml sets hydra.mode: MULTIRUN too); passing --multirun
    # makes Hydra report a bad override as itself, not as "Ambiguous value" of a sweep
    modes = {"-m", "--multirun", "-c", "--cfg", "-i", "--info", "-h", "--help", "--hydra-help"}
    modes |= {"-r", "--run", "-sc", "--shell-completion"}
    if not modes.intersection(sys.argv[1:]):
        sys.argv.insert(1, "--multirun")
    from torchrl_drs.comparison import forward_stop_signal

    forward_stop_signal()  # a kill of this process stops the local jobs too
    return _compare_app()


def compare_report(argv: list[str] | None = None) -> None:
    """``drs-compare-report SWEEP_DIR``: (re)writes the report of a finished ``drs-compare`` sweep.

    For a sweep whose launching process did not live to its end (e.g. a SLURM sweep
    launched from a login node that was left): the jobs' folders hold everything.

    Examples:
        >>> compare_report(["outputs/compare/point_pick_place/2026-01-01_00-00-00"])  # doctest: +SKIP
    """
    from torchrl_drs.comparison_report import write_report

    parser = argparse.ArgumentParser(
        prog="drs-compare-report", description=compare_report.__doc__.splitlines()[0]
    )
    parser.add_argument("sweep_dir", help="the sweep folder (hydra.sweep.dir of drs-compare)")
    parser.add_argument("--publish", default=None, help="also copy the report into this folder")
    parser.add_argument("--no-pictures", dest="pictures", action="store_false")
    args = parser.parse_args(argv)
    try:
        write_report(args.sweep_dir, publish=args.publish, pictures=args.pictures)
    except FileNotFoundError as err:
        parser.exit(2, f"drs-compare-report: error: {err}\n")


def demos(argv: list[str] | None = None) -> None:
    """``drs-demos FAMILY``: scripted success demos of a task family, for ``drs-learn demos=<file>``.

    ManiSkill families write ManiSkill's trajectory format (``.h5`` + ``.json``, the
    stage indicators stored beside each trajectory); the pure-torch point family a
    ``.pt`` TensorDict. ``--assets`` picks the family's model set (its
    ``asset_option``: objects, faucets, cabinets), ``--split`` its training or test
    tasks. Every family with a scripted demonstrator is listed by ``drs-demos --help``;
    nothing here is per family (see :class:`~torchrl_drs.envs.family.TaskFamily`).

    Examples:
        >>> demos(["pick_place", "--num", "100", "--out", "demos/pick_place_train.h5"])  # doctest: +SKIP
    """
    from torchrl_drs.envs.family import family_names, get_family

    parser = argparse.ArgumentParser(
        prog="drs-demos",
        description=demos.__doc__.splitlines()[0],
        epilog="families: " + ", ".join(family_names()),
    )
    parser.add_argument("family", help="a task family (see the list below)")
    parser.add_argument(
        "--num", type=int, default=None, help="successful episodes to save (default: the paper's)"
    )
    parser.add_argument("--out", default=None, help="output path (default: demos/<family>_<split>)")
    parser.add_argument("--split", default="train", help="train | test")
    parser.add_argument(
        "--assets", default=None, help="the family's model set (e.g. generated); default: its first"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-attempts", type=int, default=None)
    parser.add_argument(
        "--action-noise",
        type=float,
        default=0.0,
        help="std of Gaussian noise on every executed action dimension (recorded as executed)",
    )
    parser.add_argument(
        "--no-stratify",
        dest="stratify",
        action="store_false",
        help="keep every success (default: at most ceil(num / models) demos per model)",
    )
    parser.add_argument(
        "--allow-missing-models",
        action="store_true",
        help="keep a set that leaves some of the family's models without a demo",
    )
    parser.add_argument(
        "--reward-mode",
        default="sparse",
        choices=("sparse", "dense", "normalized_dense"),
        help="the env's reward mode while recording, which the file's rewards are in "
        "(default sparse; reward=dense runs with algo.demo_ratio need normalized_dense)",
    )
    parser.add_argument(
        "--agent",
        default=None,
        help="a drs-learn / drs-reuse run directory: record its trained agent's successful "
        "episodes instead of the script's (the paper's demos came from RL agents)",
    )
    args = parser.parse_args(argv)
    try:
        family = get_family(args.family)
    except KeyError as err:
        parser.error(str(err.args[0]))
    if family.scripted_policy is None and family.demo_writer is None and args.agent is None:
        hint = (
            " Fix: --agent <run dir> records a trained agent's demos."
            if family.agent_demo_writer is not None
            else ""
        )
        parser.error(f"task family {family.name!r} has no scripted demonstrator.{hint}")
    env_kwargs = {}
    if args.assets is not None:
        if family.asset_option is None:
            parser.error(f"--assets: task family {family.name!r} has no model sets.")
        env_kwargs[family.asset_option] = args.assets
    # the family writes the demos itself (a .pt), not ManiSkill's scripted recorder
    own_writer = family.demo_writer is not None or (
        args.agent is not None and family.agent_demo_writer is not None
    )
    if own_writer:
        given = [
            flag
            for flag, on in (
                ("--action-noise", args.action_noise != 0),
                ("--no-stratify", not args.stratify),
                ("--allow-missing-models", args.allow_missing_models),
                ("--reward-mode", args.reward_mode != "sparse"),
                ("--agent", args.agent is not None and family.agent_demo_writer is None),
            )
            if on
        ]
        if given:
            parser.error(
                f"{', '.join(given)}: task family {family.name!r} writes its demos with its own "
                "writer, which has no such option (they apply to the scripted recorder of the "
                "ManiSkill families). Fix: leave them out."
            )
    suffix = ".pt" if own_writer else ".h5"
    out = args.out or f"demos/{family.name}_{args.split}{suffix}"
    try:
        family.make_demos(
            args.num,
            out,
            split=args.split,
            seed=args.seed,
            max_attempts=args.max_attempts,
            **(
                {"agent": args.agent}
                if own_writer
                else dict(
                    action_noise=args.action_noise,
                    stratify=args.stratify,
                    allow_missing_models=args.allow_missing_models,
                    agent=args.agent,
                    reward_mode=args.reward_mode,
                )
            ),
            **env_kwargs,
        )
    except (ValueError, RuntimeError, FileNotFoundError) as err:
        parser.error(str(err))


def inspect_reward(argv: list[str] | None = None) -> None:
    """``drs-inspect REWARD.pt --task TASK``: the learned reward along demos and policy episodes.

    Rebuilds the artifact's family env from a task config (``conf/task/<TASK>.yaml``;
    further Hydra overrides after the options, e.g. ``task.env.objects=ycb``), runs the
    reward over the demos (``--demos``) and over ``--episodes`` episodes of a policy
    (``--policy``: ``random``, uniform random actions, or a run directory: that run's
    trained agent, greedy), and writes ``reward.png`` (the
    reward per step, coloured by stage, the stage bands behind) and ``inspect.md`` (per
    head: saturated states, logits, whether the reward rises along the demos) into
    ``--out`` (default ``inspect/`` beside the artifact). A head whose reward term is at
    its floor on more than 90 % of the policy's states gets a ``WARNING`` line. A task
    of another family or observation layout is refused (exit status 2).

    Examples:
        >>> inspect_reward(["outputs/learn/.../reward.pt", "--task", "point_pick_place_train",
        ...                 "--demos", "demos.pt"])  # doctest: +SKIP
    """
    from hydra.errors import HydraException

    from torchrl_drs.artifact import RewardCompatibilityError
    from torchrl_drs.inspection import POLICIES, inspect_artifact
    from torchrl_drs.trainer import ConfigError

    parser = argparse.ArgumentParser(
        prog="drs-inspect", description=inspect_reward.__doc__.splitlines()[0]
    )
    parser.add_argument("reward", help="a reward artifact (reward.pt)")
    parser.add_argument(
        "--task", required=True, help="a task config of its family, e.g. point_pick_place_train"
    )
    parser.add_argument("--demos", default=None, help="demos (.pt, ManiSkill .h5, reference .pkl)")
    parser.add_argument("--episodes", type=int, default=16, help="policy episodes (default 16)")
    parser.add_argument(
        "--policy",
        default="random",
        help=f"one of {', '.join(sorted(POLICIES))}, or a drs-learn / drs-reuse run directory "
        "(its trained agent, greedy); default: random",
    )
    parser.add_argument(
        "--out", default=None, help="output folder (default: <artifact dir>/inspect)"
    )
    parser.add_argument(
        "--num-envs", type=int, default=None, help="envs side by side (default min(episodes, 16))"
    )
    parser.add_argument(
        "--first-states",
        type=int,
        default=128,
        help="policy first states compared with the demos' (separability; default 128)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("overrides", nargs="*", help="Hydra overrides of the task config")
    args = parser.parse_args(argv)
    try:
        inspect_artifact(
            args.reward,
            args.task,
            demos=args.demos,
            episodes=args.episodes,
            policy=args.policy,
            out=args.out,
            overrides=args.overrides,
            num_envs=args.num_envs,
            first_states=args.first_states,
            seed=args.seed,
        )
    except (RewardCompatibilityError, ConfigError, HydraException, OSError, ValueError) as err:
        parser.exit(2, f"drs-inspect: error: {err}\n")
