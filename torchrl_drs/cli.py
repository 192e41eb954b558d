"""Console commands: ``drs-learn`` and ``drs-reuse`` (Hydra apps over the installed configs), ``drs-demos``.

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
    """Trains one phase; returns the final evaluation success rate (NaN without evaluation)."""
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


def demos(argv: list[str] | None = None) -> None:
    """``drs-demos FAMILY``: scripted success demos of a ManiSkill family, in ManiSkill's .h5 format.

    ``pick_place`` (``--objects``, ``--split``), ``turn_faucet`` (``--faucets``,
    ``--split``) or ``open_cabinet_door`` (``--cabinets``, ``--split``); the file goes to ``--out`` (a .json beside it) and is what
    ``drs-learn ... demos=<file>.h5`` reads.

    Examples:
        >>> demos(["pick_place", "--num", "100", "--out", "demos/pick_place_train.h5"])  # doctest: +SKIP
    """
    parser = argparse.ArgumentParser(prog="drs-demos", description=demos.__doc__.splitlines()[0])
    parser.add_argument("family", choices=("pick_place", "turn_faucet", "open_cabinet_door"))
    parser.add_argument("--num", type=int, default=100, help="successful episodes to save")
    parser.add_argument("--out", default=None, help=".h5 path (default: demos/<family>_<split>.h5)")
    parser.add_argument("--split", default="train", choices=("train", "test"))
    parser.add_argument("--objects", default="generated", help="pick_place: generated|ycb|egad")
    parser.add_argument("--faucets", default="generated", help="turn_faucet: generated|partnet")
    parser.add_argument(
        "--cabinets", default="generated", help="open_cabinet_door: generated|partnet"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-attempts", type=int, default=None)
    args = parser.parse_args(argv)
    out = args.out or f"demos/{args.family}_{args.split}.h5"
    common = dict(split=args.split, seed=args.seed, max_attempts=args.max_attempts)
    if args.family == "pick_place":
        from torchrl_drs.envs.pick_place import make_demos

        make_demos(args.num, out, objects=args.objects, **common)
    elif args.family == "turn_faucet":
        from torchrl_drs.envs.turn_faucet import make_demos

        make_demos(args.num, out, faucets=args.faucets, **common)
    else:
        from torchrl_drs.envs.open_cabinet_door import make_demos

        make_demos(args.num, out, cabinets=args.cabinets, **common)
