# JS3C-Net: vanilla input (no prior) -- paper Tab. 3, baseline row: IoU / mIoU
# 57.0 / 24.0 (the JS3C-Net paper's numbers).
_base_ = [
    '../_base_/models/js3c-net.py',
    '../_base_/datasets/semantickitti_ssc-js3c.py',
    '../_base_/schedules/js3c-net_adam-step_100e.py',
    '../_base_/default_runtime.py',
]

model = dict(num_states=2)

# prior variant (configs/README.md, "Prior variants")
__prior = dict(semantic=None, visibility=None)
train_dataloader = dict(dataset=dict(prior=__prior))
val_dataloader = dict(dataset=dict(prior=__prior))
test_dataloader = dict(dataset=dict(prior=__prior))
