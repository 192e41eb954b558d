# @package task.env
# EGAD meshes in ManiSkill2's layout under $MS_ASSET_DIR/data/assets/mani_skill2_egad
# (info_pick_{train,eval}_v1.json[.gz], egad_<split>_set[_coacd]/<id>.obj): the EGAD eval
# split for pick_place_test (the paper's test set), its train split for pick_place_train.
# ManiSkill3 ships no EGAD download.
objects: egad
