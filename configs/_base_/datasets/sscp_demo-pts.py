# The built-in synthetic demo dataset (sscp_demo.py: train 00, val 08, the
# demo's own predictions/ as pseudo-labels, no workers) with the point inputs
# of semantickitti_ssc-pts.py (SSA-SC: prior + raw scan + GT point labels in
# training, y-flips). Unlike sscp_demo.py no crops: the points must stay
# aligned with the full 256 x 256 x 32 grid.
_base_ = ['./sscp_demo.py', '../point_inputs.py']

# as in semantickitti_ssc-pts.py, the crop left out
train_pipeline, val_pipeline, test_pipeline = ([
    u for t in _base_[f'{s}_pipeline'] if t.type != 'RandomCropSSC'
    for u in (
        [dict(t, keys=_base_.pack_keys)] if t.type == 'PackSSCInputs' else
        [t, _base_.gt_point_labels] if (s, t.type) == ('train',
                                                        'LoadSSCTarget')
        else [t])] for s in ('train', 'val', 'test'))

train_dataloader = dict(dataset=dict(pipeline=train_pipeline))
val_dataloader = dict(dataset=dict(pipeline=val_pipeline))
test_dataloader = dict(dataset=dict(pipeline=test_pipeline))
