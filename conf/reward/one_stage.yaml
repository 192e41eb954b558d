# One-stage DrS: success is the only indicator (K = 1).
defaults:
  - drs
  - _self_
name: one_stage
one_stage: true
