# Turn-faucet family, TEST faucets (never seen while learning the reward).
defaults:
  - turn_faucet_train
  - _self_
name: turn_faucet_test
env:
  split: test
