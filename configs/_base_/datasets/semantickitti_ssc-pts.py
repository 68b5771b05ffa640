# SemanticKITTI SSC for SSA-SC, which reads the raw scan besides the prior:
# the pipelines of semantickitti_ssc.py (the paper's full recipe: semantic
# pseudo-labels + visibility) with `points` packed, and GT point labels
# ('gt_pts_semantic_mask') loaded in training for SSA-SC's optional per-point
# segmentation loss (unused by default: model.point_seg_loss_weight=0).
# Batch 2 (the SSA-SC recipe). Augmentation: y-flips only, which mirror the
# points with the grids (RandomFlipSSC). The full 256 x 256 x 32 grid always
# (no crops: the points must stay aligned with the grid).
# The variants semantickitti_ssc-pts_<priors>.py inherit this file and only
# replace the pipelines.
_base_ = ['./semantickitti_ssc.py']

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
    dict(type='LoadPseudoLabels', source='label'),
    dict(type='RaycastVisibility', delta=0.2, safety_margin=5, mode='ours'),
    dict(type='BuildPriorTensor', semantic=True, visibility=True),
    dict(type='RandomFlipSSC', flip_ratio_y=0.5),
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

train_dataloader = dict(
    batch_size=2,
    dataset=dict(pipeline=train_pipeline))
val_dataloader = dict(dataset=dict(pipeline=val_pipeline))
test_dataloader = dict(dataset=dict(pipeline=test_pipeline))
