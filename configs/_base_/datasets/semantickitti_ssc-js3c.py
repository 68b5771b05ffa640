# SemanticKITTI SSC for JS3C-Net: the pipelines of semantickitti_ssc-pts.py
# (the full recipe + the raw scan + GT point labels in training, for the
# segmentation loss), packing the per-point pseudo-labels too
# (`pts_semantic_mask`, JS3C-Net's semantic prior). Batch 2 (the JS3C-Net
# yaml). No completion-grid flips (the JS3C-Net recipe:
# get_dataset(augment=False)); the model itself rotates / flips the
# segmentation branch's coordinates in training (model.seg_augment).
# The full 256 x 256 x 32 grid always (no crops).
_base_ = ['./semantickitti_ssc-pts.py']

# keys absent from a frame are skipped (no pseudo-labels in the baseline /
# visibility-only variants; val/test load no GT point labels)
pack_keys = ('prior', 'points', 'pts_semantic_mask', 'gt_pts_semantic_mask')

train_pipeline, val_pipeline, test_pipeline = ([
    dict(t, keys=pack_keys) if t.type == 'PackSSCInputs' else t
    for t in _base_[f'{s}_pipeline'] if t.type != 'RandomFlipSSC'
] for s in ('train', 'val', 'test'))

train_dataloader = dict(dataset=dict(pipeline=train_pipeline))
val_dataloader = dict(dataset=dict(pipeline=val_pipeline))
test_dataloader = dict(dataset=dict(pipeline=test_pipeline))
