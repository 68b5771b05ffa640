# The built-in synthetic demo dataset (sscp_demo.py: train 00, val 08, the
# demo's own predictions/ as pseudo-labels, batch 2, no workers) with the
# JS3C-Net pipelines of semantickitti_ssc-js3c.py (prior + raw scan +
# pseudo-labels + GT point labels in training, no completion-grid flips).
# Unlike sscp_demo.py no crops: the points must stay aligned with the full
# 256 x 256 x 32 grid.
_base_ = ['./sscp_demo.py']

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
# keys absent from a frame are skipped (no pseudo-labels in the baseline /
# visibility-only variants; val/test load no GT point labels)
pack_keys = ('prior', 'points', 'pts_semantic_mask', 'gt_pts_semantic_mask')

train_pipeline = [
    dict(type='LoadLidarScan'),
    dict(type='LoadSSCTarget'),
    gt_point_labels,
    dict(type='LoadPseudoLabels', source='label'),
    dict(type='RaycastVisibility', delta=0.2, safety_margin=5, mode='ours'),
    dict(type='BuildPriorTensor', semantic=True, visibility=True),
    dict(type='PackSSCInputs', keys=pack_keys),
]
val_pipeline = [
    dict(type='LoadLidarScan'),
    dict(type='LoadSSCTarget'),
    dict(type='LoadPseudoLabels', source='label'),
    dict(type='RaycastVisibility', delta=0.2, safety_margin=5, mode='ours'),
    dict(type='BuildPriorTensor', semantic=True, visibility=True),
    dict(type='PackSSCInputs', keys=pack_keys),
]
test_pipeline = [
    dict(type='LoadLidarScan'),
    dict(type='LoadSSCTarget', allow_missing=True),
    dict(type='LoadPseudoLabels', source='label'),
    dict(type='RaycastVisibility', delta=0.2, safety_margin=5, mode='ours'),
    dict(type='BuildPriorTensor', semantic=True, visibility=True),
    dict(type='PackSSCInputs', keys=pack_keys),
]

train_dataloader = dict(dataset=dict(pipeline=train_pipeline))
val_dataloader = dict(dataset=dict(pipeline=val_pipeline))
test_dataloader = dict(dataset=dict(pipeline=test_pipeline))
