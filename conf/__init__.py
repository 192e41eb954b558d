"""Hydra configs of torchrl-drs, installed with the package as ``torchrl_drs.conf``."""
