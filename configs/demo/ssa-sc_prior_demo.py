# SSA-SC with semantic (emulated segmentor) + visibility priors on the
# built-in demo dataset: a CPU smoke run of the point-based backbone at full
# 256 x 256 x 32 resolution (SSA-SC cannot train on crops: the raw scan and
# the grid must stay aligned).
#   python tools/train.py configs/demo/ssa-sc_prior_demo.py
# generates data/sscp_demo if missing, trains, validates at the end and
# prints the SSC metric table. ssa-sc_baseline_demo.py inherits this file
# (identical schedule) and only removes the priors.
_base_ = [
    '../_base_/models/ssa-sc.py',
    '../_base_/datasets/sscp_demo-pts.py',
    '../_base_/schedules/ssa-sc_adam-exp_80e.py',
    '../_base_/default_runtime.py',
]

model = dict(num_states=21)

# A smoke run, sized for 2 CPU cores (~2 min there, estimated from the measured
# per-step times): 1 epoch over the first 4 train frames (2 iterations at
# batch 2), then validation on the first 2 val frames.
max_epochs = 1
train_cfg = dict(max_epochs=max_epochs, val_interval=max_epochs)
# the schedule base's ExponentialLR, ended at max_epochs
param_scheduler = [dict(_base_.param_scheduler[0], end=max_epochs)]
train_dataloader = dict(batch_size=2, dataset=dict(max_frames=4))
val_dataloader = dict(dataset=dict(max_frames=2))
default_hooks = dict(
    logger=dict(interval=1),
    checkpoint=dict(interval=max_epochs, max_keep_ckpts=1))
log_processor = dict(window_size=1)
