# Runtime shared by every sscp config (mmengine Runner).
default_scope = 'sscp'
custom_imports = dict(imports=['sscp_plugin'], allow_failed_imports=False)

default_hooks = dict(
    timer=dict(type='IterTimerHook'),
    logger=dict(type='LoggerHook', interval=50),
    param_scheduler=dict(type='ParamSchedulerHook'),
    # one checkpoint per epoch, the 3 newest kept, plus the best val mIoU
    # (SSCMetric reports plain names: 'mIoU', 'IoU', ...). mmengine's
    # CheckpointHook with write-new-then-prune order: a kill at any instant
    # leaves a resumable work dir and a best file (sscp_plugin/engine/
    # checkpoint_hook.py; 'sscp.AtomicCheckpointHook' from other scopes).
    checkpoint=dict(
        type='AtomicCheckpointHook',
        interval=1,
        by_epoch=True,
        max_keep_ckpts=3,
        save_best='mIoU',
        rule='greater'),
    sampler_seed=dict(type='DistSamplerSeedHook'),
)

# Reseeds random / numpy / torch from (seed, epoch, rank) at every train
# epoch, so a resumed run draws the augmentations of an uninterrupted one
# (docs/reliability.md); here so that Runner.from_cfg users get it too.
# Opt out: reseed_every_epoch = False (tools/train.py then drops it).
# SkippedFramesHook logs the count of frames a dataset with
# skip_bad_frames=True skipped in each epoch (a no-op otherwise).
custom_hooks = [dict(type='EpochSeedHook'), dict(type='SkippedFramesHook')]

env_cfg = dict(
    cudnn_benchmark=False,
    mp_cfg=dict(mp_start_method='fork', opencv_num_threads=0),
    dist_cfg=dict(backend='nccl'),  # use 'gloo' for CPU-only multi-process
)

vis_backends = [dict(type='LocalVisBackend')]
visualizer = dict(
    type='Visualizer', vis_backends=vis_backends, name='visualizer')
log_processor = dict(type='LogProcessor', window_size=50, by_epoch=True)
log_level = 'INFO'

# SSCRunner (sscp_plugin/engine/runner.py): mmengine's Runner loading
# checkpoints strictly (load_from, resume, tools/test.py), the SSC-Priors
# release's .pt files converted by content and their priors checked against
# the pipeline. checkpoint_strict = False allows partial loads (a warning
# lists what was not loaded).
runner_type = 'SSCRunner'
checkpoint_strict = True
load_from = None
resume = False
randomness = dict(seed=0)

# Checkpoint unpickling (torch >= 2.6, see sscp_plugin/utils/checkpoint.py):
# None/False = trusted files (our own Runner checkpoints; needed for resume),
# True = weights_only=True for every local load (external weights of unknown
# origin; or per file: load_from = 'weights-only://path.pth').
checkpoint_weights_only = None
