# SemanticKITTI SSC (official tree layout) with the paper's full input
# recipe: semantic pseudo-labels + visibility (ours).
#
#   data_root/sequences/XX/{velodyne,labels,voxels}/...
#   pseudo_label_root/sequences/XX/predictions/NNNNNN.label  (uint32 raw ids,
#       the format WaffleIron's eval_kitti.py / Pointcept write)
#
# The prior steps below are the only place the priors and their parameters
# (delta, safety margin) are written: the other dataset bases derive their
# pipelines from these, and a leaf config picks its prior variant by dropping
# or overriding these steps (configs/README.md, "Prior variants").
dataset_type = 'SemanticKittiSSCDataset'
data_root = 'data/semantickitti/dataset'
# Segmentor predictions (Tab. 1: WaffleIron, MinkUNet, WaffleIron+TTA). Leaf
# configs point this to another tree; the pipeline is the same.
pseudo_label_root = 'data/semantickitti/pseudo_labels/waffleiron-tta'
# 0 for v1.1 voxel data, 1 for the old v1.0 data; 'auto' detects it from the
# first frame (logged) -- see tools/check_dataset.py.
z_offset = 'auto'

# Semantic prior: segmentor pseudo-labels voted into the occupied voxels.
# Visibility prior: dense markers every delta = 0.2 m along each ray, EMPTY
# only outside the 5x5x5 safety volume around occupied voxels.
__priors = [
    dict(type='LoadPseudoLabels', source='label'),
    dict(type='RaycastVisibility', delta=0.2, safety_margin=5, mode='ours'),
    dict(type='BuildPriorTensor', semantic=True, visibility=True),
]
__pack = dict(type='PackSSCInputs', keys=('prior', ))

train_pipeline = [
    dict(type='LoadLidarScan'),
    dict(type='LoadSSCTarget'),
    *__priors,
    # y-flips only: an x-flip would make the rays come from the far face.
    dict(type='RandomFlipSSC', flip_ratio_y=0.5),
    __pack,
]
# val: the same priors, no augmentation, labels required.
val_pipeline = [
    dict(type='LoadLidarScan'),
    dict(type='LoadSSCTarget'), *__priors, __pack
]
# test: labels optional, so the same pipeline runs on the test split
# (--cfg-options test_dataloader.dataset.split=test --submission-dir DIR).
test_pipeline = [
    dict(type='LoadLidarScan'),
    dict(type='LoadSSCTarget', allow_missing=True),
    *__priors,
    __pack,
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
