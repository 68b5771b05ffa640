# The demo recipe study (README "Demo results"): LMSCNet-SS on the built-in
# synthetic demo data (data/sscp_demo), every row with the main job's
# schedule and model (lmscnet-ss_prior_demo.py: 90 epochs x 6 steps of 4
# crops, PyTorch's default initialisation, the shared-occupancy input
# coding), three seeds per row (randomness.seed = 0, 1, 2). Rows: the
# paper's Tab. 1-3 variants that fit a CPU budget, the semantic oracle as an
# upper bound, the ICIP visibility oracle, and the paper's literal one-hot
# input against the main job's coding.
#   python tools/study.py configs/studies/study_demo.py --jobs 2
# (two runs at a time, one thread each; 21 runs, ~2 h on 2 CPU cores)
# writes work_dirs/study_demo/{study.md,study.csv,teaser.png}. The numbers
# are demo numbers (synthetic scenes, a few frames), NOT SemanticKITTI ones.
# The same rows under the original LMSCNet initialisation (the paper
# configs' init): add --cfg-options model.init_cfg=None --work-root
# work_dirs/study_demo_original-init.
# A quick end-to-end check of the machinery (minutes, not a result):
#   python tools/study.py configs/studies/study_demo.py \
#       --work-root /tmp/study_quick --cfg-options train_cfg.max_epochs=1 \
#       train_dataloader.dataset.max_frames=4 \
#       val_dataloader.dataset.max_frames=2
#
# Not listed: SSA-SC / JS3C-Net (their demo configs are smoke-test sized:
# a full-grid step costs ~30-60 s on CPU, so no meaningful demo schedule
# fits) and SemCity-AE (no demo config at CPU cost).
study = dict(
    name='demo',
    title='Demo study (synthetic demo data, CPU; not SemanticKITTI numbers)',
    work_root='work_dirs/study_demo',
    seeds=[0, 1, 2],
    teaser=dict(metric='mIoU', variants=['+vis', '+sem', '+sem+vis']),
    rows=[
        dict(
            backbone='LMSCNet-SS',
            variant='baseline',
            baseline=True,
            config='configs/demo/lmscnet-ss_baseline_demo.py'),
        dict(
            backbone='LMSCNet-SS',
            variant='+sem+vis',
            config='configs/demo/lmscnet-ss_prior_demo.py'),
        dict(
            backbone='LMSCNet-SS',
            variant='+sem+vis (literal one-hot)',
            config='configs/demo/lmscnet-ss_prior_demo.py',
            name='lmscnet-ss_prior_demo_literal-one-hot',
            cfg_options={
                'model.unknown_as_zero': False,
                'model.shared_occupancy': False
            }),
        dict(
            backbone='LMSCNet-SS',
            variant='+vis',
            config='configs/demo/lmscnet-ss_vis_demo.py'),
        dict(
            backbone='LMSCNet-SS',
            variant='+sem',
            config='configs/demo/lmscnet-ss_sem_demo.py'),
        dict(
            backbone='LMSCNet-SS',
            variant='+sem(oracle)+vis',
            config='configs/demo/lmscnet-ss_sem-gt-vis_demo.py'),
        dict(
            backbone='LMSCNet-SS',
            variant='+vis(ICIP oracle)',
            config='configs/demo/lmscnet-ss_vis-gt_demo.py'),
    ],
)
