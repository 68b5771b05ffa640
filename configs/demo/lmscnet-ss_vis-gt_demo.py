# LMSCNet-SS on the demo dataset with the ICIP paper's visibility oracle
# (RaycastVisibility(mode='oracle'): every GT-empty voxel EMPTY, return
# voxels OCCUPIED, the rest UNKNOWN), the schedule of
# lmscnet-ss_prior_demo.py (inherited) -- the demo's paper Tab. 2 (c). An
# upper bound: it reads GT at the input.
#   python tools/train.py configs/demo/lmscnet-ss_vis-gt_demo.py
# = lmscnet-ss_vis_demo with the ICIP visibility oracle for ours
_base_ = ['./lmscnet-ss_vis_demo.py']

# prior variant (configs/README.md, "Prior variants")
__prior = dict(visibility='oracle')
train_dataloader = val_dataloader = test_dataloader = dict(
    dataset=dict(prior=__prior))
