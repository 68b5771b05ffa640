# JS3C-Net: the ICIP visibility oracle (GT-empty voxels EMPTY, return voxels
# OCCUPIED, the rest UNKNOWN; RaycastVisibility(mode="oracle")) -- beyond the
# paper tables.
_base_ = [
    '../_base_/models/js3c-net.py',
    '../_base_/datasets/semantickitti_ssc-js3c.py',
    '../_base_/schedules/js3c-net_adam-step_100e.py',
    '../_base_/default_runtime.py',
]

model = dict(num_states=3)

# prior variant (configs/README.md): the base's prior steps, each dropped
# (None) or updated
__prior = dict(
    LoadPseudoLabels=None,
    RaycastVisibility=dict(mode='oracle'),
    BuildPriorTensor=dict(semantic=False))
train_pipeline, val_pipeline, test_pipeline = ([
    dict(t, **__prior.get(t.type, {})) for t in _base_[f'{s}_pipeline']
    if __prior.get(t.type, {}) is not None
] for s in ('train', 'val', 'test'))
train_dataloader, val_dataloader, test_dataloader = (
    dict(dataset=dict(pipeline=p, pseudo_label_root=None))
    for p in (train_pipeline, val_pipeline, test_pipeline))
