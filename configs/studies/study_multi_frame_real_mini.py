# Multi-frame visibility prior (docs/multi_frame.md), training effect on the
# real mini benchmark (docs/ssc_labels.md#real-data-mini-benchmark): the
# semantic oracle + single-frame visibility vs + the free space of the 4
# previous scans (val track), three seeds each. First build the tree:
#   python tools/make_ssc_labels.py ../shared/data/semantickitti_mini \
#       --sequences 00 01 02 03 --out data/real_mini --dense --link-inputs
#   python tools/study.py configs/studies/study_multi_frame_real_mini.py \
#       --jobs 2
study = dict(
    name='multi_frame_real_mini',
    title=('Multi-frame visibility prior, K = 4 (semantickitti_mini, '
           '10-scan targets, CPU)'),
    work_root='work_dirs/study_multi_frame_real_mini',
    seeds=[0, 1, 2],
    teaser=dict(metric='mIoU', variants=['sem(oracle)+vis, K=4']),
    rows=[
        dict(
            backbone='LMSCNet-SS',
            variant='sem(oracle)+vis (single frame)',
            baseline=True,
            config='configs/real_mini/lmscnet-ss_sem-gt-vis_real-mini.py'),
        dict(
            backbone='LMSCNet-SS',
            variant='sem(oracle)+vis, K=4',
            config='configs/real_mini/lmscnet-ss_sem-gt-vis-mf4_real-mini.py'),
    ],
)
