# Open-cabinet-door family, TEST cabinets (never seen while learning the reward).
defaults:
  - open_cabinet_door_train
  - _self_
name: open_cabinet_door_test
env:
  split: test
