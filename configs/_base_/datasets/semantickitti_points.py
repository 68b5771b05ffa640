# SemanticKITTI lidar segmentation (scans + point labels), the training data
# of the semantic prior's segmentor: WaffleIron's official data path
# (valeoai/WaffleIron: datasets/pc_dataset.py, launch_train.py and
# WaffleIron-48-256__kitti.yaml) as registered transforms.
#
#   data_root/sequences/XX/{velodyne,labels}/NNNNNN.{bin,label}
#
# Every scan of the split is a sample (frames='all', as the official
# trainer; 'ssc' keeps only the SSC benchmark's every-5th frames).
# Train: random 0.1 m voxel pick, the 20,000 points nearest to a random
# point, two independent z-rotations (coordinates; feature copy of x, y),
# an x-or-y flip with probability 2/3 and a +-10 % scale of the features
# xyz + radius; then the field-of-view crop, projection cells and 16
# neighbours. Val: the first point of each voxel, no augmentation, outputs
# carried back to every point of the scan (the metric scores all of them).
# Not included: the official Instance CutMix and PolarMix
# (docs/pseudo_labels.md).
#
# The geometry below must equal the model's (configs/waffleiron/
# waffleiron-48-256_semantickitti.py); a leaf config that changes the
# model's planes rebuilds the pipelines (see waffleiron-small_*_demo.py).
dataset_type = 'SemanticKittiPointDataset'
data_root = 'data/semantickitti/dataset'

input_feat = ['intensity', 'xyz', 'radius']
fov_xyz = [[-50, -50, -3], [50, 50, 2]]
dim_proj = [2, 1, 0]
grids_size = [[250, 250], [250, 12], [250, 12]]
voxel_size = 0.1
num_neighbors = 16
max_points = 20000

train_pipeline = [
    dict(type='LoadLidarScan', nonfinite='keep'),
    dict(type='LoadPointSegLabels'),
    dict(type='PointSegFeatures', input_feat=input_feat),
    dict(
        type='PointVoxelDownsample',
        voxel_size=voxel_size,
        shuffle=True,
        keep_full=False),
    dict(type='LimitNumPoints', max_points=max_points, random_centre=True),
    dict(type='RandomRotatePoints', columns=(0, 1)),
    dict(type='RandomRotatePoints', columns=(4, 5)),
    dict(type='RandomFlipPoints', prob=2 / 3),
    dict(type='RandomScalePoints', columns=(4, 5, 6, 7), range=0.1),
    dict(
        type='PackPointSegInputs',
        fov_xyz=fov_xyz,
        dim_proj=dim_proj,
        grids_size=grids_size,
        num_neighbors=num_neighbors),
]
test_pipeline = [
    dict(type='LoadLidarScan', nonfinite='keep'),
    dict(type='LoadPointSegLabels'),
    dict(type='PointSegFeatures', input_feat=input_feat),
    dict(type='PointVoxelDownsample', voxel_size=voxel_size),
    dict(
        type='PackPointSegInputs',
        fov_xyz=fov_xyz,
        dim_proj=dim_proj,
        grids_size=grids_size,
        num_neighbors=num_neighbors,
        upsample=True),
]

# what the splits' loaders and datasets share
__loader = dict(batch_size=4, num_workers=8, persistent_workers=True)
__dataset = dict(type=dataset_type, data_root=data_root)
train_dataloader = dict(
    __loader,
    drop_last=True,
    sampler=dict(type='DefaultSampler', shuffle=True),
    dataset=dict(__dataset, split='train', pipeline=train_pipeline))
val_dataloader = dict(
    __loader,
    drop_last=False,
    sampler=dict(type='DefaultSampler', shuffle=False),
    dataset=dict(
        __dataset, split='val', test_mode=True, pipeline=test_pipeline))
test_dataloader = val_dataloader

val_evaluator = dict(type='PointSegMetric')
test_evaluator = val_evaluator
