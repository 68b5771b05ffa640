# Demo study: baseline vs both priors (emulated segmentor + our visibility)
# for the backbones that have demo configs, on the built-in synthetic demo
# data (data/sscp_demo), sized for 2 CPU cores (estimated <= 30 min in all:
# LMSCNet-SS ~10 min per row, SSA-SC ~2 min per row).
#   python tools/study.py configs/demo/study_demo.py
# writes work_dirs/study_demo/{study.md,study.csv,teaser.png}. The numbers
# are demo numbers (synthetic scenes, a few frames), NOT SemanticKITTI ones.
# A quick end-to-end check of the machinery (minutes, not a result):
#   python tools/study.py configs/demo/study_demo.py \
#       --work-root /tmp/study_quick --cfg-options train_cfg.max_epochs=1 \
#       train_dataloader.dataset.max_frames=4 \
#       val_dataloader.dataset.max_frames=2
#
# Not listed: JS3C-Net (configs/demo/js3c-net_prior_demo.py has no demo
# baseline config to compare to, and its two rows would exceed the budget).
study = dict(
    name='demo',
    title='Demo study (synthetic demo data, CPU; not SemanticKITTI numbers)',
    work_root='work_dirs/study_demo',
    cfg_options=dict(),  # applied to every row, e.g. {'randomness.seed': 1}
    teaser=dict(metric='mIoU', variants='each'),
    rows=[
        dict(backbone='LMSCNet-SS', variant='baseline', baseline=True,
             config='configs/demo/lmscnet-ss_baseline_demo.py'),
        dict(backbone='LMSCNet-SS', variant='+sem+vis',
             config='configs/demo/lmscnet-ss_prior_demo.py'),
        dict(backbone='SSA-SC', variant='baseline', baseline=True,
             config='configs/demo/ssa-sc_baseline_demo.py'),
        dict(backbone='SSA-SC', variant='+sem+vis',
             config='configs/demo/ssa-sc_prior_demo.py'),
    ],
)
