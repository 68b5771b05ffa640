# The built-in synthetic demo dataset (sscp_demo.py) with the JS3C-Net
# pipelines of semantickitti_ssc-js3c.py: those of sscp_demo-pts.py (prior +
# raw scan + GT point labels in training, no crops) packing the per-point
# pseudo-labels too, and no completion-grid flips.
_base_ = ['./sscp_demo-pts.py']

# as in semantickitti_ssc-js3c.py
pack_keys = ('prior', 'points', 'pts_semantic_mask', 'gt_pts_semantic_mask')

__pack = [dict(type='PackSSCInputs', keys=pack_keys)]
# no memory cache: the demo's kept the steps up to the flip, and there is
# no flip here (the JS3C-Net demo reads 4 frames once)
train_dataloader = dict(
    dataset=dict(
        prior=dict(flip=None), post_pipeline=__pack, memory_cache=None))
val_dataloader = dict(dataset=dict(post_pipeline=__pack))
test_dataloader = dict(dataset=dict(post_pipeline=__pack))
