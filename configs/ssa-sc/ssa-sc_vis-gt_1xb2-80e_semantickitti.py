# SSA-SC: the ICIP visibility oracle (GT-empty voxels EMPTY, return voxels
# OCCUPIED, the rest UNKNOWN; RaycastVisibility(mode="oracle")) -- beyond the
# paper tables.
# = ssa-sc_vis with the ICIP visibility oracle for ours
_base_ = ['./ssa-sc_vis_1xb2-80e_semantickitti.py']

# prior variant (configs/README.md, "Prior variants")
__prior = dict(visibility='oracle')
train_dataloader = val_dataloader = test_dataloader = dict(
    dataset=dict(prior=__prior))
