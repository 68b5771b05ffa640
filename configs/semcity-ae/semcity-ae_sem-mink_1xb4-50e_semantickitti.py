# SemCity-AE: semantic prior, MinkUNet pseudo-labels -- paper Tab. 1 (h).
_base_ = [
    '../_base_/models/semcity-ae.py',
    '../_base_/datasets/semantickitti_ssc.py',
    '../_base_/schedules/semcity-ae_adam-cosine_50e.py',
    '../_base_/default_runtime.py',
]

model = dict(num_states=21)

# per-point predictions of MinkUNet (sequences/XX/predictions/*.label)
pseudo_label_root = 'data/semantickitti/pseudo_labels/minkunet'
# prior variant (configs/README.md): the base's prior steps, each dropped
# (None) or updated
__prior = dict(
    RaycastVisibility=None,
    BuildPriorTensor=dict(visibility=False),
    # no rays in the input: flip x and y, as the original does
    RandomFlipSSC=dict(flip_ratio_x=0.5))
train_pipeline, val_pipeline, test_pipeline = ([
    dict(t, **__prior.get(t.type, {})) for t in _base_[f'{s}_pipeline']
    if __prior.get(t.type, {}) is not None
] for s in ('train', 'val', 'test'))
train_dataloader, val_dataloader, test_dataloader = (
    dict(dataset=dict(pipeline=p, pseudo_label_root=pseudo_label_root))
    for p in (train_pipeline, val_pipeline, test_pipeline))
