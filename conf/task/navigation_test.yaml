# Navigation, map B (gates moved; never seen while learning).
defaults:
  - navigation_train
  - _self_
name: navigation_test
env:
  map: B
