"""Learn a DrS reward on a task family's training tasks (the same app as ``drs-learn``).

python recipes/learn_reward.py task=pick_cube total_steps=200000
python recipes/learn_reward.py -m seed=0,1,2
"""

import sys

import hydra
from omegaconf import DictConfig

from torchrl_drs.cli import exit_on_moved_keys, run


@hydra.main(version_base=None, config_path="../conf", config_name="learn")
def main(cfg: DictConfig) -> float:
    return run(cfg)


if __name__ == "__main__":
    exit_on_moved_keys(sys.argv[1:])
    main()
