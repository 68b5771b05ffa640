# SemCity-AE: the ICIP visibility oracle, "perfect knowledge of empty space"
# (GT-empty voxels EMPTY, return voxels OCCUPIED, the rest UNKNOWN;
# RaycastVisibility(mode="oracle")) -- paper Tab. 2 (f).
# = semcity-ae_vis with the ICIP visibility oracle for ours
_base_ = ['./semcity-ae_vis_1xb4-50e_semantickitti.py']

# prior variant (configs/README.md, "Prior variants")
__prior = dict(visibility='oracle')
train_dataloader = val_dataloader = test_dataloader = dict(
    dataset=dict(prior=__prior))
