# The main job: LMSCNet-SS with semantic (emulated segmentor) + visibility
# priors on the built-in demo dataset, at CPU cost (2 cores).
#   python tools/train.py configs/demo/lmscnet-ss_prior_demo.py
# generates data/sscp_demo if missing, trains, validates at the end and
# prints the SSC metric table. lmscnet-ss_baseline_demo.py inherits this
# file (identical schedule) and only removes the priors.
#
# CPU budget (<= 10 min on 2 cores for install + generation + training +
# validation): 90 epochs x 6 steps of batch 4 on random 48 x 48 x 32 crops
# (0.6-1.4 s per step on a quiet 2-core machine, see README), validation on
# the 8 full-grid val frames.
#
# Demo recipe (shared by the baseline), measured on the demo val split
# (docs/demo_results.md): 540 steps instead of the paper's ~77k, so
# * class weights: LMSCNet's 1 / ln(f) -- nearly flat, max/min < 2 -- leave
#   every rare class unlearned in both models; the cube-root inverse
#   frequency weights of the JS3C-Net / SemCity recipes ('semcity') give
#   rare classes a gradient within the budget;
# * 4 crops per step (not 2 larger ones) and lr 2e-3 (x 0.99 per epoch):
#   with 2 crops of 64 x 64 per step the prior model's result swung from
#   15 to 21 mIoU across seeds -- a class (fence, vegetation) is learned or
#   not depending on the seed; more crops per step steady the gradient;
# * input coding: the shared-occupancy re-coding of the one-hot prior
#   (unknown_as_zero + shared_occupancy; docs/priors.md), not the paper's
#   literal one-hot: with the original LMSCNet init the literal one-hot fell
#   below the baseline here (docs/demo_recipe.md, seeds 0-2: 12.3 vs 17.3
#   mIoU), the re-coding did not (19.0).
#   The full configs keep the paper's recipe (literal one-hot).
# * initialisation: PyTorch's default (init_cfg=dict()), not the original
#   LMSCNet one the paper configs use -- a demo-only deviation, measured
#   (docs/demo_recipe.md): under the original init
#   the prior model reaches the same ~19 mIoU but the baseline learns
#   faster within 540 steps (17.3 vs 11.2 mIoU), so the gap is +1.7
#   instead of the default init's; both tables are in docs/demo_recipe.md.
_base_ = [
    '../_base_/models/lmscnet-ss.py',
    '../_base_/datasets/sscp_demo.py',
    '../_base_/schedules/lmscnet-ss_adam-exp_80e.py',
    '../_base_/default_runtime.py',
]

model = dict(
    num_states=21,
    class_weights='semcity',
    unknown_as_zero=True,
    shared_occupancy=True,
    init_cfg=dict())  # PyTorch's default init (see above)

max_epochs = 90
train_cfg = dict(max_epochs=max_epochs, val_interval=max_epochs)
optim_wrapper = dict(optimizer=dict(lr=2e-3))
# the schedule base's ExponentialLR, x 0.99 per epoch, ended at max_epochs
param_scheduler = [dict(_base_.param_scheduler[0], gamma=0.99, end=max_epochs)]
default_hooks = dict(
    logger=dict(interval=5),
    checkpoint=dict(interval=max_epochs, max_keep_ckpts=1))
log_processor = dict(window_size=5)
