"""Reuse a learned reward (frozen) or a baseline reward on a test task (the same app as ``drs-reuse``).

python recipes/reuse_reward.py reward.checkpoint=outputs/learn/.../reward.pt
python recipes/reuse_reward.py -m seed=0,1,2 reward=drs,sparse reward.checkpoint=...
"""

import sys

import hydra
from omegaconf import DictConfig

from torchrl_drs.cli import exit_on_moved_keys, run


@hydra.main(version_base=None, config_path="../conf", config_name="reuse")
def main(cfg: DictConfig) -> float:
    return run(cfg)


if __name__ == "__main__":
    exit_on_moved_keys(sys.argv[1:])
    main()
