# Real-data mini benchmark (docs/ssc_labels.md#real-data-mini-benchmark):
# LMSCNet-SS on the semantickitti_mini sample (real SemanticKITTI scans;
# SSC targets from tools/make_ssc_labels.py over the sample's 10-scan
# windows), train 00-02, validate on 03, the demo's CPU schedule, three
# seeds per row. First build the tree:
#   python tools/make_ssc_labels.py ../shared/data/semantickitti_mini \
#       --sequences 00 01 02 03 --out data/real_mini --dense --link-inputs
#   python tools/study.py configs/studies/study_real_mini.py --jobs 2
# (two runs at a time, one thread each; 9 runs) writes
# work_dirs/study_real_mini/{study.md,study.csv,teaser.png}.
study = dict(
    name='real_mini',
    title=('Real-data mini benchmark (semantickitti_mini, 10-scan targets, '
           'CPU)'),
    work_root='work_dirs/study_real_mini',
    seeds=[0, 1, 2],
    teaser=dict(metric='mIoU', variants=['+vis', '+sem(oracle)+vis']),
    rows=[
        dict(
            backbone='LMSCNet-SS',
            variant='baseline',
            baseline=True,
            config='configs/real_mini/lmscnet-ss_baseline_real-mini.py'),
        dict(
            backbone='LMSCNet-SS',
            variant='+vis',
            config='configs/real_mini/lmscnet-ss_vis_real-mini.py'),
        dict(
            backbone='LMSCNet-SS',
            variant='+sem(oracle)+vis',
            config='configs/real_mini/lmscnet-ss_sem-gt-vis_real-mini.py'),
    ],
)
