# The built-in synthetic demo dataset (sscp_demo.py: train 00, val 08, the
# demo's own predictions/ as pseudo-labels, no workers) with the point inputs
# of semantickitti_ssc-pts.py (SSA-SC: prior + raw scan + GT point labels in
# training, y-flips). Unlike sscp_demo.py no crops: the points must stay
# aligned with the full 256 x 256 x 32 grid.
_base_ = ['./sscp_demo.py', '../point_inputs.py']


def __point_inputs(pipeline, train=False):
    """``pipeline`` packing the point inputs, without the crop; in
    training with the GT point labels loaded right after the target."""
    steps = [
        dict(t, keys=_base_.pack_keys) if t.type == 'PackSSCInputs' else t
        for t in pipeline if t.type != 'RandomCropSSC'
    ]
    if train:
        at = [t['type'] for t in steps].index('LoadSSCTarget') + 1
        steps.insert(at, _base_.gt_point_labels)
    return steps


train_pipeline = __point_inputs(_base_.train_pipeline, train=True)
val_pipeline = __point_inputs(_base_.val_pipeline)
test_pipeline = __point_inputs(_base_.test_pipeline)

train_dataloader = dict(dataset=dict(pipeline=train_pipeline))
val_dataloader = dict(dataset=dict(pipeline=val_pipeline))
test_dataloader = dict(dataset=dict(pipeline=test_pipeline))
