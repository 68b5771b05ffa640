# SemanticKITTI SSC for SSA-SC, which reads the raw scan besides the prior:
# the pipelines of semantickitti_ssc.py (the full recipe) with the point
# inputs of ../point_inputs.py -- `points` packed, and GT point labels
# ('gt_pts_semantic_mask') loaded in training for SSA-SC's optional per-point
# segmentation loss (unused by default: model.point_seg_loss_weight=0).
# Batch 2 (the SSA-SC recipe). Augmentation: y-flips only, which mirror the
# points with the grids (RandomFlipSSC). The full 256 x 256 x 32 grid always
# (no crops: the points must stay aligned with the grid).
_base_ = ['./semantickitti_ssc.py', '../point_inputs.py']

__pack = [dict(type='PackSSCInputs', keys=_base_.pack_keys)]
train_dataloader = dict(
    batch_size=2,
    dataset=dict(pipeline=_base_.train_load_pipeline, post_pipeline=__pack))
val_dataloader = dict(dataset=dict(post_pipeline=__pack))
test_dataloader = dict(dataset=dict(post_pipeline=__pack))
