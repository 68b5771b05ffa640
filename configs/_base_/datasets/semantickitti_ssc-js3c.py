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

__pack = [dict(type='PackSSCInputs', keys=pack_keys)]
train_dataloader = dict(
    dataset=dict(prior=dict(flip=None), post_pipeline=__pack))
val_dataloader = dict(dataset=dict(post_pipeline=__pack))
test_dataloader = dict(dataset=dict(post_pipeline=__pack))
