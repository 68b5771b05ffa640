# SemanticKITTI SSC (official tree layout) with the paper's full input
# recipe: semantic pseudo-labels + visibility (ours). The variants in
# semantickitti_ssc_*.py inherit this file and only replace the pipelines.
#
#   data_root/sequences/XX/{velodyne,labels,voxels}/...
#   pseudo_label_root/sequences/XX/predictions/NNNNNN.label  (uint32 raw ids,
#       the format WaffleIron's eval_kitti.py / Pointcept write)
dataset_type = 'SemanticKittiSSCDataset'
data_root = 'data/semantickitti/dataset'
# Segmentor predictions (Tab. 1: WaffleIron, MinkUNet, WaffleIron+TTA). Leaf
# configs point this to another tree; the pipeline is the same.
pseudo_label_root = 'data/semantickitti/pseudo_labels/waffleiron-tta'
# 0 for v1.1 voxel data, 1 for the old v1.0 data; 'auto' detects it from the
# first frame (logged) -- see tools/check_dataset.py.
z_offset = 'auto'

train_pipeline = [
    dict(type='LoadLidarScan'),
    dict(type='LoadSSCTarget'),
    dict(type='LoadPseudoLabels', source='label'),
    dict(type='RaycastVisibility', delta=0.2, safety_margin=5, mode='ours'),
    dict(type='BuildPriorTensor', semantic=True, visibility=True),
    # y-flips only: an x-flip would make the rays come from the far face.
    dict(type='RandomFlipSSC', flip_ratio_y=0.5),
    dict(type='PackSSCInputs', keys=('prior', )),
]
# val: the same priors, no augmentation, labels required.
val_pipeline = [
    dict(type='LoadLidarScan'),
    dict(type='LoadSSCTarget'),
    dict(type='LoadPseudoLabels', source='label'),
    dict(type='RaycastVisibility', delta=0.2, safety_margin=5, mode='ours'),
    dict(type='BuildPriorTensor', semantic=True, visibility=True),
    dict(type='PackSSCInputs', keys=('prior', )),
]
# test: labels optional, so the same pipeline runs on the test split
# (--cfg-options test_dataloader.dataset.split=test --submission-dir DIR).
test_pipeline = [
    dict(type='LoadLidarScan'),
    dict(type='LoadSSCTarget', allow_missing=True),
    dict(type='LoadPseudoLabels', source='label'),
    dict(type='RaycastVisibility', delta=0.2, safety_margin=5, mode='ours'),
    dict(type='BuildPriorTensor', semantic=True, visibility=True),
    dict(type='PackSSCInputs', keys=('prior', )),
]

train_dataloader = dict(
    batch_size=4,
    num_workers=4,
    persistent_workers=True,
    sampler=dict(type='DefaultSampler', shuffle=True),
    dataset=dict(
        type=dataset_type,
        data_root=data_root,
        split='train',
        z_offset=z_offset,
        pseudo_label_root=pseudo_label_root,
        pipeline=train_pipeline,
        test_mode=False))
val_dataloader = dict(
    batch_size=1,
    num_workers=4,
    persistent_workers=True,
    drop_last=False,
    sampler=dict(type='DefaultSampler', shuffle=False),
    dataset=dict(
        type=dataset_type,
        data_root=data_root,
        split='val',
        z_offset=z_offset,
        pseudo_label_root=pseudo_label_root,
        pipeline=val_pipeline,
        test_mode=True))
# The paper reports the val split (sequence 08); use split='test' for a
# benchmark submission.
test_dataloader = dict(
    batch_size=1,
    num_workers=4,
    persistent_workers=True,
    drop_last=False,
    sampler=dict(type='DefaultSampler', shuffle=False),
    dataset=dict(
        type=dataset_type,
        data_root=data_root,
        split='val',
        z_offset=z_offset,
        pseudo_label_root=pseudo_label_root,
        pipeline=test_pipeline,
        test_mode=True))

val_evaluator = dict(type='SSCMetric')
test_evaluator = val_evaluator
