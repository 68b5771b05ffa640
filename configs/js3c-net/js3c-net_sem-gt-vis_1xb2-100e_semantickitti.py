# JS3C-Net: GT semantics + visibility (ours) -- paper Tab. 3, Oracle row: IoU
# / mIoU 57.8 / 33.7.
_base_ = [
    '../_base_/models/js3c-net.py',
    '../_base_/datasets/semantickitti_ssc-js3c.py',
    '../_base_/schedules/js3c-net_adam-step_100e.py',
    '../_base_/default_runtime.py',
]

model = dict(num_states=21)

# prior variant (configs/README.md, "Prior variants")
__prior = dict(semantic='gt')
train_dataloader = dict(dataset=dict(prior=__prior))
val_dataloader = dict(dataset=dict(prior=__prior))
test_dataloader = dict(dataset=dict(prior=__prior))
