# HalfCheetah, test variant (never seen while learning): the same task, with the damping
# of the front-leg joints (fthigh, fshin, ffoot) x1.5, which makes running fast harder.
defaults:
  - halfcheetah_train
  - _self_
name: halfcheetah_test
env:
  variant: test
