# Seed sweep of the main job: LMSCNet-SS without priors vs with both priors
# (emulated segmentor + our visibility) on the built-in demo data, three
# seeds each (randomness.seed = 0, 1, 2), the main job's schedule. Single
# demo runs swing by several mIoU; the mean and the paired per-seed gap are
# what the README reports.
#   python tools/study.py configs/studies/study_demo_seeds.py --jobs 2
# (two rows at a time, one thread each: ~30 min on 2 CPU cores) writes
# work_dirs/study_demo_seeds/{study.md,study.csv,teaser.png}. Demo numbers
# (synthetic scenes, a few frames), NOT SemanticKITTI ones.
study = dict(
    name='demo_seeds',
    title='Demo seed sweep (synthetic demo data, CPU; not SemanticKITTI '
    'numbers)',
    work_root='work_dirs/study_demo_seeds',
    seeds=[0, 1, 2],
    teaser=dict(metric='mIoU', variants='each'),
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
    ],
)
