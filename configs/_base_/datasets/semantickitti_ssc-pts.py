# SemanticKITTI SSC for SSA-SC, which reads the raw scan besides the prior:
# the pipelines of semantickitti_ssc.py (the full recipe) with the point
# inputs of ../point_inputs.py -- `points` packed, and GT point labels
# ('gt_pts_semantic_mask') loaded in training for SSA-SC's optional per-point
# segmentation loss (unused by default: model.point_seg_loss_weight=0).
# Batch 2 (the SSA-SC recipe). Augmentation: y-flips only, which mirror the
# points with the grids (RandomFlipSSC). The full 256 x 256 x 32 grid always
# (no crops: the points must stay aligned with the grid).
_base_ = ['./semantickitti_ssc.py', '../point_inputs.py']


def __point_inputs(pipeline, train=False):
    """``pipeline`` packing the point inputs; in training with the
    GT point labels loaded right after the target."""
    steps = [
        dict(t, keys=_base_.pack_keys) if t.type == 'PackSSCInputs' else t
        for t in pipeline
    ]
    if train:
        at = [t['type'] for t in steps].index('LoadSSCTarget') + 1
        steps.insert(at, _base_.gt_point_labels)
    return steps


train_pipeline = __point_inputs(_base_.train_pipeline, train=True)
val_pipeline = __point_inputs(_base_.val_pipeline)
test_pipeline = __point_inputs(_base_.test_pipeline)

train_dataloader = dict(batch_size=2, dataset=dict(pipeline=train_pipeline))
val_dataloader = dict(dataset=dict(pipeline=val_pipeline))
test_dataloader = dict(dataset=dict(pipeline=test_pipeline))
