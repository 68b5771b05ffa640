# Visibility prior only (paper Tab. 2 (b)/(e)): dense markers every
# 0.2 m along each ray, 5x5x5 safety volume around occupied voxels;
# states OCCUPIED / EMPTY / UNKNOWN (3 states).
_base_ = ['./semantickitti_ssc.py']

train_pipeline = [
    dict(type='LoadLidarScan'),
    dict(type='LoadSSCTarget'),
    dict(type='RaycastVisibility', delta=0.2, safety_margin=5,
         mode='ours'),
    dict(type='BuildPriorTensor', semantic=False, visibility=True),
    dict(type='RandomFlipSSC', flip_ratio_y=0.5),
    dict(type='PackSSCInputs', keys=('prior', )),
]
val_pipeline = [
    dict(type='LoadLidarScan'),
    dict(type='LoadSSCTarget'),
    dict(type='RaycastVisibility', delta=0.2, safety_margin=5,
         mode='ours'),
    dict(type='BuildPriorTensor', semantic=False, visibility=True),
    dict(type='PackSSCInputs', keys=('prior', )),
]
test_pipeline = [
    dict(type='LoadLidarScan'),
    dict(type='LoadSSCTarget', allow_missing=True),
    dict(type='RaycastVisibility', delta=0.2, safety_margin=5,
         mode='ours'),
    dict(type='BuildPriorTensor', semantic=False, visibility=True),
    dict(type='PackSSCInputs', keys=('prior', )),
]

train_dataloader = dict(
    dataset=dict(pipeline=train_pipeline, pseudo_label_root=None))
val_dataloader = dict(
    dataset=dict(pipeline=val_pipeline, pseudo_label_root=None))
test_dataloader = dict(
    dataset=dict(pipeline=test_pipeline, pseudo_label_root=None))
