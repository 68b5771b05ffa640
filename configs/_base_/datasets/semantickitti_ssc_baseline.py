# Vanilla input (paper Tab. 1 (a)/(f)): the scan occupancy only,
# states OCCUPIED / UNKNOWN (2 states).
_base_ = ['./semantickitti_ssc.py']

train_pipeline = [
    dict(type='LoadLidarScan'),
    dict(type='LoadSSCTarget'),
    dict(type='BuildPriorTensor', semantic=False, visibility=False),
    dict(type='RandomFlipSSC', flip_ratio_y=0.5),
    dict(type='PackSSCInputs', keys=('prior', )),
]
val_pipeline = [
    dict(type='LoadLidarScan'),
    dict(type='LoadSSCTarget'),
    dict(type='BuildPriorTensor', semantic=False, visibility=False),
    dict(type='PackSSCInputs', keys=('prior', )),
]
test_pipeline = [
    dict(type='LoadLidarScan'),
    dict(type='LoadSSCTarget', allow_missing=True),
    dict(type='BuildPriorTensor', semantic=False, visibility=False),
    dict(type='PackSSCInputs', keys=('prior', )),
]

train_dataloader = dict(
    dataset=dict(pipeline=train_pipeline, pseudo_label_root=None))
val_dataloader = dict(
    dataset=dict(pipeline=val_pipeline, pseudo_label_root=None))
test_dataloader = dict(
    dataset=dict(pipeline=test_pipeline, pseudo_label_root=None))
