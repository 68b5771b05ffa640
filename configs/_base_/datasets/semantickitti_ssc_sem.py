# Semantic prior from segmentor pseudo-labels (paper Tab. 1 (b)-(d),
# (g)-(i)), no visibility: 21 states, no voxel EMPTY. The segmentor is
# chosen by `pseudo_label_root`.
_base_ = ['./semantickitti_ssc.py']

train_pipeline = [
    dict(type='LoadLidarScan'),
    dict(type='LoadSSCTarget'),
    dict(type='LoadPseudoLabels', source='label'),
    dict(type='BuildPriorTensor', semantic=True, visibility=False),
    dict(type='RandomFlipSSC', flip_ratio_y=0.5),
    dict(type='PackSSCInputs', keys=('prior', )),
]
val_pipeline = [
    dict(type='LoadLidarScan'),
    dict(type='LoadSSCTarget'),
    dict(type='LoadPseudoLabels', source='label'),
    dict(type='BuildPriorTensor', semantic=True, visibility=False),
    dict(type='PackSSCInputs', keys=('prior', )),
]
test_pipeline = [
    dict(type='LoadLidarScan'),
    dict(type='LoadSSCTarget', allow_missing=True),
    dict(type='LoadPseudoLabels', source='label'),
    dict(type='BuildPriorTensor', semantic=True, visibility=False),
    dict(type='PackSSCInputs', keys=('prior', )),
]

train_dataloader = dict(dataset=dict(pipeline=train_pipeline))
val_dataloader = dict(dataset=dict(pipeline=val_pipeline))
test_dataloader = dict(dataset=dict(pipeline=test_pipeline))
