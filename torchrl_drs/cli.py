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

import hydra
from omegaconf import DictConfig

CONFIG_PATH = "pkg://torchrl_drs.conf"


def run(cfg: DictConfig) -> float:
    """Trains one phase; returns the final evaluation success rate (NaN without evaluation)."""
    from torchrl_drs.trainer import train

    return float(train(cfg).get("eval/success_rate", float("nan")))


learn = hydra.main(version_base=None, config_path=CONFIG_PATH, config_name="learn")(run)
reuse = hydra.main(version_base=None, config_path=CONFIG_PATH, config_name="reuse")(run)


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
