# LMSCNet-SS on the demo dataset with the ICIP paper's visibility oracle
# (RaycastVisibility(mode='oracle'): every GT-empty voxel EMPTY, return
# voxels OCCUPIED, the rest UNKNOWN), the schedule of
# lmscnet-ss_prior_demo.py (inherited) -- the demo's paper Tab. 2 (c). An
# upper bound: it reads GT at the input.
#   python tools/train.py configs/demo/lmscnet-ss_vis-gt_demo.py
_base_ = ['./lmscnet-ss_prior_demo.py']

model = dict(num_states=3)

# prior variant (configs/README.md): the base's prior steps, each dropped
# (None) or updated -- the crop stays as in the prior model
# prior variant (configs/README.md, "Prior variants")
__prior = dict(semantic=None, visibility='oracle')
train_dataloader = dict(dataset=dict(prior=__prior))
val_dataloader = dict(dataset=dict(prior=__prior))
test_dataloader = dict(dataset=dict(prior=__prior))
