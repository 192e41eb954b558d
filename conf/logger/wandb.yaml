# metrics.csv + Weights & Biases; `logger.mode=offline` works without network.
backend: wandb
mode: online
project: torchrl-drs
