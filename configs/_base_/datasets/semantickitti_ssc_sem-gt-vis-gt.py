# GT semantics + visibility oracle (both priors from GT; an upper
# bound beyond the paper tables).
_base_ = ['./semantickitti_ssc.py']

train_pipeline = [
    dict(type='LoadLidarScan'),
    dict(type='LoadSSCTarget'),
    dict(type='LoadPseudoLabels', source='gt'),
    dict(type='RaycastVisibility', delta=0.2, safety_margin=5,
         mode='oracle'),
    dict(type='BuildPriorTensor', semantic=True, visibility=True),
    dict(type='RandomFlipSSC', flip_ratio_y=0.5),
    dict(type='PackSSCInputs', keys=('prior', )),
]
val_pipeline = [
    dict(type='LoadLidarScan'),
    dict(type='LoadSSCTarget'),
    dict(type='LoadPseudoLabels', source='gt'),
    dict(type='RaycastVisibility', delta=0.2, safety_margin=5,
         mode='oracle'),
    dict(type='BuildPriorTensor', semantic=True, visibility=True),
    dict(type='PackSSCInputs', keys=('prior', )),
]
test_pipeline = [
    dict(type='LoadLidarScan'),
    dict(type='LoadSSCTarget', allow_missing=True),
    dict(type='LoadPseudoLabels', source='gt'),
    dict(type='RaycastVisibility', delta=0.2, safety_margin=5,
         mode='oracle'),
    dict(type='BuildPriorTensor', semantic=True, visibility=True),
    dict(type='PackSSCInputs', keys=('prior', )),
]

train_dataloader = dict(
    dataset=dict(pipeline=train_pipeline, pseudo_label_root=None))
val_dataloader = dict(
    dataset=dict(pipeline=val_pipeline, pseudo_label_root=None))
test_dataloader = dict(
    dataset=dict(pipeline=test_pipeline, pseudo_label_root=None))
