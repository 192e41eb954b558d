"""Generated model sets (objects, faucets, cabinets) in ManiSkill's asset layouts.

Deterministic and cached under ``~/.cache/torchrl_drs``; they stand in offline for the
YCB / EGAD / PartNet-Mobility downloads the paper used (which the tasks also read
when present).
"""
