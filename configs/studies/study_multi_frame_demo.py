# Multi-frame visibility prior (docs/multi_frame.md), training effect on the
# demo: the main job (LMSCNet-SS, both priors, single-frame visibility) vs
# the same with the free space of the 4 previous scans (val track), three
# seeds each.
#   python tools/study.py configs/studies/study_multi_frame_demo.py --jobs 2
# writes work_dirs/study_multi_frame_demo/{study.md,study.csv,teaser.png}.
study = dict(
    name='multi_frame_demo',
    title='Multi-frame visibility prior, K = 4 (demo, CPU)',
    work_root='work_dirs/study_multi_frame_demo',
    seeds=[0, 1, 2],
    teaser=dict(metric='mIoU', variants=['sem+vis, K=4']),
    rows=[
        dict(
            backbone='LMSCNet-SS',
            variant='sem+vis (single frame)',
            baseline=True,
            config='configs/demo/lmscnet-ss_prior_demo.py'),
        dict(
            backbone='LMSCNet-SS',
            variant='sem+vis, K=4',
            config='configs/demo/lmscnet-ss_prior-mf4_demo.py'),
    ],
)
