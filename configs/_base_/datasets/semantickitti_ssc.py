# SemanticKITTI SSC (official tree layout) with the paper's full input
# recipe: semantic pseudo-labels + visibility (ours).
#
#   data_root/sequences/XX/{velodyne,labels,voxels}/...
#   pseudo_label_root/sequences/XX/predictions/NNNNNN.label  (uint32 raw ids,
#       the format WaffleIron's eval_kitti.py / Pointcept write)
#
# The prior stage (`prior`, sscp_plugin/datasets/prior_stage.py) runs between
# the loading steps (`pipeline`) and `post_pipeline`; its scalars below are
# the only place the priors and their parameters (delta, safety margin) are
# written. A leaf config picks its prior variant by overriding them
# (configs/README.md, "Prior variants").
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
__prior = dict(semantic='label', visibility='ours', delta=0.2, margin=5)
__pack = [dict(type='PackSSCInputs', keys=('prior', ))]
# what the three splits' datasets share
__dataset = dict(
    type=dataset_type,
    data_root=data_root,
    z_offset=z_offset,
    pseudo_label_root=pseudo_label_root,
    pipeline=[dict(type='LoadLidarScan'),
              dict(type='LoadSSCTarget')],
    prior=__prior,
    post_pipeline=__pack)

train_dataloader = dict(
    batch_size=4,
    num_workers=4,
    persistent_workers=True,
    sampler=dict(type='DefaultSampler', shuffle=True),
    dataset=dict(
        __dataset,
        split='train',
        # y-flips (x-flips too when there are no rays: prior_stage.py)
        prior=dict(__prior, flip=0.5),
        test_mode=False))
# val: the same priors, no augmentation, labels required.
val_dataloader = dict(
    batch_size=1,
    num_workers=4,
    persistent_workers=True,
    drop_last=False,
    sampler=dict(type='DefaultSampler', shuffle=False),
    dataset=dict(__dataset, split='val', test_mode=True))
# The paper reports the val split (sequence 08); use split='test' for a
# benchmark submission: labels are optional, so the same pipeline runs on the
# test split (--cfg-options test_dataloader.dataset.split=test
# --submission-dir DIR).
test_dataloader = dict(
    val_dataloader,
    dataset=dict(
        val_dataloader['dataset'],
        pipeline=[
            dict(type='LoadLidarScan'),
            dict(type='LoadSSCTarget', allow_missing=True)
        ]))

val_evaluator = dict(type='SSCMetric')
test_evaluator = val_evaluator
