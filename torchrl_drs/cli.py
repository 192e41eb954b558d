"""Console commands ``drs-learn`` and ``drs-reuse`` (Hydra apps over the installed configs).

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

import hydra
from omegaconf import DictConfig

CONFIG_PATH = "pkg://torchrl_drs.conf"


def run(cfg: DictConfig) -> float:
    """Trains one phase; returns the final evaluation success rate (NaN without evaluation)."""
    from torchrl_drs.trainer import train

    return float(train(cfg).get("eval/success_rate", float("nan")))


learn = hydra.main(version_base=None, config_path=CONFIG_PATH, config_name="learn")(run)
reuse = hydra.main(version_base=None, config_path=CONFIG_PATH, config_name="reuse")(run)
