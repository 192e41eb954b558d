"""Locomotion families (paper appendix G.2): Gymnasium's MuJoCo models as batched TorchRL envs.

One module per family (``halfcheetah``). Importing this package does not import
MuJoCo; the family module does, when :func:`~torchrl_drs.envs.get_family` first
asks for it.
"""
