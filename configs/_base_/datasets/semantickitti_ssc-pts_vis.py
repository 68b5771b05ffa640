# Visibility prior only (dense markers every 0.2 m, 5x5x5 safety volume;
# states OCCUPIED / EMPTY / UNKNOWN). Pipelines of semantickitti_ssc_vis.py
# with the inputs of semantickitti_ssc-pts.py.
_base_ = ['./semantickitti_ssc-pts.py']

# GT point labels for the loss, train pipeline only: LoadPseudoLabels(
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

train_pipeline = [
    dict(type='LoadLidarScan'),
    dict(type='LoadSSCTarget'),
    gt_point_labels,
    dict(type='RaycastVisibility', delta=0.2, safety_margin=5, mode='ours'),
    dict(type='BuildPriorTensor', semantic=False, visibility=True),
    dict(type='RandomFlipSSC', flip_ratio_y=0.5),
    dict(type='PackSSCInputs', keys=pack_keys),
]
val_pipeline = [
    dict(type='LoadLidarScan'),
    dict(type='LoadSSCTarget'),
    dict(type='RaycastVisibility', delta=0.2, safety_margin=5, mode='ours'),
    dict(type='BuildPriorTensor', semantic=False, visibility=True),
    dict(type='PackSSCInputs', keys=pack_keys),
]
test_pipeline = [
    dict(type='LoadLidarScan'),
    dict(type='LoadSSCTarget', allow_missing=True),
    dict(type='RaycastVisibility', delta=0.2, safety_margin=5, mode='ours'),
    dict(type='BuildPriorTensor', semantic=False, visibility=True),
    dict(type='PackSSCInputs', keys=pack_keys),
]

train_dataloader = dict(
    dataset=dict(pipeline=train_pipeline, pseudo_label_root=None))
val_dataloader = dict(
    dataset=dict(pipeline=val_pipeline, pseudo_label_root=None))
test_dataloader = dict(
    dataset=dict(pipeline=test_pipeline, pseudo_label_root=None))
