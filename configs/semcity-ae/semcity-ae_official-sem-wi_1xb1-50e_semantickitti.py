# The SSC-Priors release's SemCity-AE + WaffleIron semantics, visibility
# 'none' (classes on occupied voxels, class-less ones 255, the rest 0).
_base_ = [
    '../_base_/models/semcity-ae.py',
    '../_base_/datasets/semantickitti_ssc-release.py',
    '../_base_/schedules/semcity-ae_adam-cosine_50e.py',
    '../_base_/default_runtime.py',
]

# prior variant (configs/README.md): the release base's prior steps, each
# dropped (None) or updated
__prior = dict(RaycastVisibility=None, BuildPriorTensor=dict(visibility=False))
train_pipeline, val_pipeline, test_pipeline = ([
    dict(t, **__prior.get(t.type, {})) for t in _base_[f'{s}_pipeline']
    if __prior.get(t.type, {}) is not None
] for s in ('train', 'val', 'test'))
train_dataloader, val_dataloader, test_dataloader = (
    dict(dataset=dict(pipeline=p))
    for p in (train_pipeline, val_pipeline, test_pipeline))
