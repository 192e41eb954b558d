# Pick-and-place family, TEST objects (never seen while learning the reward): the
# training config with split=test (generated: 256 random convex shapes).
defaults:
  - pick_place_train
  - _self_
name: pick_place_test
env:
  split: test
