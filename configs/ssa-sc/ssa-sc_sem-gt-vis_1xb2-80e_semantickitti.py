# SSA-SC: GT semantics + visibility (ours) -- paper Tab. 3, Oracle row: IoU /
# mIoU 59.8 / 40.1.
_base_ = [
    '../_base_/models/ssa-sc.py',
    '../_base_/datasets/semantickitti_ssc-pts.py',
    '../_base_/schedules/ssa-sc_adam-exp_80e.py',
    '../_base_/default_runtime.py',
]

model = dict(num_states=21)

# prior variant (configs/README.md, "Prior variants")
__prior = dict(semantic='gt')
train_dataloader = dict(dataset=dict(prior=__prior))
val_dataloader = dict(dataset=dict(prior=__prior))
test_dataloader = dict(dataset=dict(prior=__prior))
