# JS3C-Net: semantic oracle (GT point labels) -- beyond the paper tables.
_base_ = [
    '../_base_/models/js3c-net.py',
    '../_base_/datasets/semantickitti_ssc-js3c.py',
    '../_base_/schedules/js3c-net_adam-step_100e.py',
    '../_base_/default_runtime.py',
]

# semantics without visibility: no EMPTY channel in the completion input
model = dict(num_states=21, visibility_prior=False)

# prior variant (configs/README.md): the base's prior steps, each dropped
# (None) or updated
__prior = dict(
    LoadPseudoLabels=dict(source='gt'),
    RaycastVisibility=None,
    BuildPriorTensor=dict(visibility=False))
train_pipeline, val_pipeline, test_pipeline = ([
    dict(t, **__prior.get(t.type, {})) for t in _base_[f'{s}_pipeline']
    if __prior.get(t.type, {}) is not None
] for s in ('train', 'val', 'test'))
train_dataloader, val_dataloader, test_dataloader = (
    dict(dataset=dict(pipeline=p, pseudo_label_root=None))
    for p in (train_pipeline, val_pipeline, test_pipeline))
