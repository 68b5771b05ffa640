# What the point-based models (SSA-SC, JS3C-Net) read besides the prior, for
# the dataset bases *-pts.py / *-js3c.py of either data tree (they list this
# file next to their tree's base and splice it into that tree's pipelines).
#
# GT point labels for a loss, train pipeline only: LoadPseudoLabels(
# source='gt') under mmcv's KeyMapper writes them to 'gt_pts_semantic_mask'
# and leaves the pseudo-labels in 'pts_semantic_mask' alone. The inner type
# carries the scope ('sscp.') because KeyMapper builds it from mmengine's root
# registry.
gt_point_labels = dict(
    type='KeyMapper',
    mapping=dict(pts_semantic_mask='gt_pts_semantic_mask'),
    auto_remap=True,
    transforms=[dict(type='sscp.LoadPseudoLabels', source='gt')])
# keys absent from a frame are skipped (val/test load no GT point labels)
pack_keys = ('prior', 'points', 'gt_pts_semantic_mask')
# the loading steps of training (the dataset's `pipeline`, before the prior
# stage): the GT point labels right after the target
train_load_pipeline = [
    dict(type='LoadLidarScan'),
    dict(type='LoadSSCTarget'), gt_point_labels
]
