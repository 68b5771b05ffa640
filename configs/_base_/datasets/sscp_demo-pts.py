# The built-in synthetic demo dataset (sscp_demo.py: train 00, val 08, the
# demo's own predictions/ as pseudo-labels, no workers) with the point inputs
# of semantickitti_ssc-pts.py (SSA-SC: prior + raw scan + GT point labels in
# training, y-flips). Unlike sscp_demo.py no crops: the points must stay
# aligned with the full 256 x 256 x 32 grid.
_base_ = ['./sscp_demo.py', '../point_inputs.py']

__pack = [dict(type='PackSSCInputs', keys=_base_.pack_keys)]
train_dataloader = dict(
    dataset=dict(pipeline=_base_.train_load_pipeline, post_pipeline=__pack))
val_dataloader = dict(dataset=dict(post_pipeline=__pack))
# labels optional (sscp_demo.py tests with the val pipeline)
test_dataloader = dict(
    dataset=dict(
        pipeline=[
            dict(type='LoadLidarScan'),
            dict(type='LoadSSCTarget', allow_missing=True)
        ],
        post_pipeline=__pack))
