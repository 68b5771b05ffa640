# The demo's semantic prior from its own trained WaffleIron against the noise
# emulator's (docs/demo_results.md): the main job (+sem+vis, emulated
# segmentor) and the same job on the pseudo-labels of
# configs/waffleiron/waffleiron-small_1xb4-30e_demo.py, with the baseline,
# three seeds each, the schedule of the demo study. The work root is the
# demo study's, so its baseline and +sem+vis runs are reused when they are
# there (same merged configs); the table goes to its own out_dir.
# Needs the WaffleIron pseudo-labels first (data/sscp_demo_wi; the commands
# in configs/demo/lmscnet-ss_sem-wi-vis_demo.py), then
#   python tools/study.py configs/studies/study_demo_segmentor.py --jobs 2
# = study_demo.py (its work root and seeds; its baseline and +sem+vis rows,
# the same runs) with the WaffleIron row in place of the others
_base_ = ['./study_demo.py']

study = dict(
    name='demo_segmentor',
    title='Demo: emulated segmentor vs the demo-trained WaffleIron (synthetic '
    'demo data, CPU; not SemanticKITTI numbers)',
    out_dir='work_dirs/study_demo_segmentor',
    teaser=dict(variants=['+sem+vis', '+sem(WaffleIron)+vis']),
    rows=[
        *_base_.study.rows[:2],
        dict(
            backbone='LMSCNet-SS',
            variant='+sem(WaffleIron)+vis',
            config='configs/demo/lmscnet-ss_sem-wi-vis_demo.py'),
    ],
)
