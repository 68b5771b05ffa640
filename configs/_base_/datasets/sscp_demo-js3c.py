# The built-in synthetic demo dataset (sscp_demo.py) with the JS3C-Net
# pipelines of semantickitti_ssc-js3c.py: those of sscp_demo-pts.py (prior +
# raw scan + GT point labels in training, no crops) packing the per-point
# pseudo-labels too, and no completion-grid flips.
_base_ = ['./sscp_demo-pts.py']

# as in semantickitti_ssc-js3c.py
pack_keys = ('prior', 'points', 'pts_semantic_mask', 'gt_pts_semantic_mask')

train_pipeline, val_pipeline, test_pipeline = ([
    dict(t, keys=pack_keys) if t.type == 'PackSSCInputs' else t
    for t in _base_[f'{s}_pipeline'] if t.type != 'RandomFlipSSC'
] for s in ('train', 'val', 'test'))

train_dataloader = dict(dataset=dict(pipeline=train_pipeline))
val_dataloader = dict(dataset=dict(pipeline=val_pipeline))
test_dataloader = dict(dataset=dict(pipeline=test_pipeline))
