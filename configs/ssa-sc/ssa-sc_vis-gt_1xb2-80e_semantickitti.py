# SSA-SC: the ICIP visibility oracle (GT-empty voxels EMPTY, return voxels
# OCCUPIED, the rest UNKNOWN; RaycastVisibility(mode="oracle")) -- beyond the
# paper tables.
_base_ = [
    '../_base_/models/ssa-sc.py',
    '../_base_/datasets/semantickitti_ssc-pts.py',
    '../_base_/schedules/ssa-sc_adam-exp_80e.py',
    '../_base_/default_runtime.py',
]

model = dict(num_states=3)

# prior variant (configs/README.md, "Prior variants")
__prior = dict(semantic=None, visibility='oracle')
train_dataloader = dict(dataset=dict(prior=__prior))
val_dataloader = dict(dataset=dict(prior=__prior))
test_dataloader = dict(dataset=dict(prior=__prior))
