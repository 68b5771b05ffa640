# The main job: LMSCNet-SS with semantic (emulated segmentor) + visibility
# priors on the built-in demo dataset, at CPU cost (2 cores).
#   python tools/train.py configs/demo/lmscnet-ss_prior_demo.py
# generates data/sscp_demo if missing, trains, validates at the end and
# prints the SSC metric table. lmscnet-ss_baseline_demo.py inherits this
# file (identical schedule) and only removes the priors.
#
# CPU budget (<= 10 min on 2 cores for generation + training + validation):
# 60 epochs x 12 steps of batch 2 on random 64 x 64 x 32 crops (~0.5 s per
# step on a quiet 2-core machine), validation on the 8 full-grid val frames.
#
# Demo recipe (shared by the baseline): 720 steps instead of the paper's
# ~77k, so the LMSCNet class weights 1 / ln(f) -- nearly flat, max/min < 2 --
# leave every rare class unlearned in both models; the cube-root inverse
# frequency weights of the JS3C-Net / SemCity recipes ('semcity') give rare
# classes a gradient within the budget. The full configs keep the paper's.
_base_ = [
    '../_base_/models/lmscnet-ss.py',
    '../_base_/datasets/sscp_demo.py',
    '../_base_/schedules/lmscnet-ss_adam-exp_80e.py',
    '../_base_/default_runtime.py',
]

model = dict(num_states=21, class_weights='semcity')

max_epochs = 60
train_cfg = dict(max_epochs=max_epochs, val_interval=max_epochs)
param_scheduler = [
    dict(type='ExponentialLR', gamma=0.98, by_epoch=True, begin=0,
         end=max_epochs),
]
train_dataloader = dict(batch_size=2)
default_hooks = dict(
    logger=dict(interval=5),
    checkpoint=dict(interval=max_epochs, max_keep_ckpts=1))
log_processor = dict(window_size=5)
