# @package task.env
# A control for the generated sets: the same 80 training primitives and, for
# pick_place_test, the same 256 convex shapes as objects=generated scaled to the
# primitives' heights and masses (rank-matched; torchrl_drs.envs.maniskill.assets.objects),
# so that shape, not size, is what separates the test objects from the training ones.
# E.g. drs-reuse task=pick_place_test objects=generated_sized reward=drs reward.checkpoint=...
objects: generated_sized
