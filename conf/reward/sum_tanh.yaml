# Ablation (appendix E.3): sum_k tanh(D_k(s')) over all trained heads.
defaults:
  - drs
  - _self_
name: sum_tanh
formulation: sum_tanh
