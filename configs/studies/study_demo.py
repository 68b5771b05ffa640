# Demo study: LMSCNet-SS without priors, with the visibility prior only and
# with both priors (emulated segmentor + our visibility) -- the rows of the
# paper's Table 2 that fit a CPU budget -- on the built-in synthetic demo
# data (data/sscp_demo), each with the main job's schedule (60 epochs x 12
# steps, ~7 min per row on 2 CPU cores; about 21 min in all).
#   python tools/study.py configs/studies/study_demo.py
# writes work_dirs/study_demo/{study.md,study.csv,teaser.png}. The numbers
# are demo numbers (synthetic scenes, a few frames), NOT SemanticKITTI ones.
# A quick end-to-end check of the machinery (minutes, not a result):
#   python tools/study.py configs/studies/study_demo.py \
#       --work-root /tmp/study_quick --cfg-options train_cfg.max_epochs=1 \
#       train_dataloader.dataset.max_frames=4 \
#       val_dataloader.dataset.max_frames=2
#
# Not listed: SSA-SC / JS3C-Net (their demo configs are smoke-test sized:
# a full-grid step costs ~30-60 s on CPU, so no meaningful demo schedule
# fits) and SemCity-AE (no demo config at CPU cost).
_vis_only = {
    'model.num_states': 3,  # OCCUPIED, EMPTY, UNKNOWN
    'train_dataloader.dataset.pipeline.4.semantic': False,
    'val_dataloader.dataset.pipeline.4.semantic': False,
    'test_dataloader.dataset.pipeline.4.semantic': False,
}
study = dict(
    name='demo',
    title='Demo study (synthetic demo data, CPU; not SemanticKITTI numbers)',
    work_root='work_dirs/study_demo',
    cfg_options=dict(),  # applied to every row, e.g. {'randomness.seed': 1}
    teaser=dict(metric='mIoU', variants='each'),
    rows=[
        dict(
            backbone='LMSCNet-SS',
            variant='baseline',
            baseline=True,
            config='configs/demo/lmscnet-ss_baseline_demo.py'),
        dict(
            backbone='LMSCNet-SS',
            variant='+vis',
            config='configs/demo/lmscnet-ss_prior_demo.py',
            name='lmscnet-ss_vis_demo',
            cfg_options=_vis_only),
        dict(
            backbone='LMSCNet-SS',
            variant='+sem+vis',
            config='configs/demo/lmscnet-ss_prior_demo.py'),
    ],
)
