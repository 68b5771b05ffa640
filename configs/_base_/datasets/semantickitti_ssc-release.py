# SemanticKITTI SSC with the priors of the SSC-Priors release
# (astra-vision/SSC-Priors @a6690b3): its 'dense' visibility (samples every
# 0.2 m from the sensor, no safety volume) and its input values
# (coding='release': 21 states for all four inputs). Trained on plain
# WaffleIron pseudo-labels, evaluated on WaffleIron+TTA ones, batch 1, its
# flip draw (x, y, both or none x3) applied after the priors. Leaves switch
# semantics / visibility off in `prior` (docs/fidelity.md).
#
#   pseudo-labels: {root}/{waffleiron,waffleiron_tta}/sequences/XX/
#                  predictions/NNNNNN.label (the release's tree)
dataset_type = 'SemanticKittiSSCDataset'
data_root = 'data/semantickitti/dataset'
train_pseudo_label_root = 'data/semantickitti/pseudo_labels/waffleiron'
test_pseudo_label_root = 'data/semantickitti/pseudo_labels/waffleiron_tta'
# the release reads v1.1 voxels (no layer shift); 'auto' also runs on v1.0
z_offset = 'auto'

__prior = dict(
    semantic='label',
    visibility='release',
    delta=0.2,
    margin=None,
    coding='release')
__pack = [dict(type='PackSSCInputs', keys=('prior', ))]

# what the three splits' datasets share
__dataset = dict(
    type=dataset_type,
    data_root=data_root,
    z_offset=z_offset,
    pipeline=[dict(type='LoadLidarScan'),
              dict(type='LoadSSCTarget')],
    prior=__prior,
    post_pipeline=__pack)

train_dataloader = dict(
    batch_size=1,
    num_workers=4,
    persistent_workers=True,
    sampler=dict(type='DefaultSampler', shuffle=True),
    dataset=dict(
        __dataset,
        split='train',
        pseudo_label_root=train_pseudo_label_root,
        prior=dict(__prior, flip='release'),
        test_mode=False))
val_dataloader = dict(
    batch_size=1,
    num_workers=4,
    persistent_workers=True,
    drop_last=False,
    sampler=dict(type='DefaultSampler', shuffle=False),
    dataset=dict(
        __dataset,
        split='val',
        pseudo_label_root=test_pseudo_label_root,
        test_mode=True))
# the val loader, labels optional: the same pipeline runs on the test split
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
