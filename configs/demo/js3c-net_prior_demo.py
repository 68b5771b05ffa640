# JS3C-Net with semantic (emulated segmentor pseudo-labels on the points) +
# visibility (EMPTY channel) priors on the built-in demo dataset: a CPU smoke
# run at full 256 x 256 x 32 resolution (no crops: the raw scan and the grid
# must stay aligned; no completion-grid flips, the JS3C-Net recipe).
#   python tools/train.py configs/demo/js3c-net_prior_demo.py
_base_ = [
    '../_base_/models/js3c-net.py',
    '../_base_/datasets/sscp_demo-js3c.py',
    '../_base_/schedules/js3c-net_adam-step_100e.py',
    '../_base_/default_runtime.py',
]

model = dict(num_states=21)

# A smoke run, sized for 2 CPU cores (~5 min there, estimated from the measured
# per-step times): 1 epoch over the first 4 train frames (2 iterations at
# batch 2), then validation on the first 2 val frames.
max_epochs = 1
train_cfg = dict(max_epochs=max_epochs, val_interval=max_epochs)
# the schedule base's StepLR, ended at max_epochs
param_scheduler = [dict(_base_.param_scheduler[0], end=max_epochs)]
train_dataloader = dict(batch_size=2, dataset=dict(max_frames=4))
val_dataloader = dict(dataset=dict(max_frames=2))
default_hooks = dict(
    logger=dict(interval=1),
    checkpoint=dict(interval=max_epochs, max_keep_ckpts=1))
log_processor = dict(window_size=1)
