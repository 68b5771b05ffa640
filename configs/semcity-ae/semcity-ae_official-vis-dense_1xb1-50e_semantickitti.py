# The SSC-Priors release's SemCity-AE + 'dense' visibility, semantics 'none'
# (occupied 1, ray-crossed 0, the rest 255).
_base_ = [
    '../_base_/models/semcity-ae.py',
    '../_base_/datasets/semantickitti_ssc-release.py',
    '../_base_/schedules/semcity-ae_adam-cosine_50e.py',
    '../_base_/default_runtime.py',
]

# prior variant (configs/README.md): the release base's prior steps, each
# dropped (None) or updated
__prior = dict(LoadPseudoLabels=None, BuildPriorTensor=dict(semantic=False))
train_pipeline, val_pipeline, test_pipeline = ([
    dict(t, **__prior.get(t.type, {})) for t in _base_[f'{s}_pipeline']
    if __prior.get(t.type, {}) is not None
] for s in ('train', 'val', 'test'))
train_dataloader, val_dataloader, test_dataloader = (
    dict(dataset=dict(pipeline=p, pseudo_label_root=None))
    for p in (train_pipeline, val_pipeline, test_pipeline))
