# SemanticKITTI SSC for JS3C-Net: the pipelines of semantickitti_ssc.py (the
# paper's full recipe: semantic pseudo-labels + visibility) packing what
# JS3C-Net reads besides the prior: the raw scan (`points`), the per-point
# pseudo-labels (`pts_semantic_mask`, its semantic prior) and, in training,
# the GT point labels of its segmentation loss (`gt_pts_semantic_mask`).
# Batch 2 (the JS3C-Net yaml). No completion-grid flips (the JS3C-Net recipe:
# get_dataset(augment=False)); the model itself rotates / flips the
# segmentation branch's coordinates in training (model.seg_augment).
# The full 256 x 256 x 32 grid always (no crops).
# The variants semantickitti_ssc-js3c_<priors>.py inherit this file and only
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

train_dataloader = dict(
    batch_size=2,
    dataset=dict(pipeline=train_pipeline))
val_dataloader = dict(dataset=dict(pipeline=val_pipeline))
test_dataloader = dict(dataset=dict(pipeline=test_pipeline))
