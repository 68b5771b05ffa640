# LMSCNet-SS: vanilla input (occupancy only) -- paper Tab. 1 (a), Tab. 2, Tab.
# 3 baseline.
_base_ = [
    '../_base_/models/lmscnet-ss.py',
    '../_base_/datasets/semantickitti_ssc.py',
    '../_base_/schedules/lmscnet-ss_adam-exp_80e.py',
    '../_base_/default_runtime.py',
]

model = dict(num_states=2)

# prior variant (configs/README.md): the base's prior steps, each dropped
# (None) or updated
__prior = dict(
    LoadPseudoLabels=None,
    RaycastVisibility=None,
    BuildPriorTensor=dict(semantic=False, visibility=False),
    # no rays in the input: flip x and y, as the original does
    RandomFlipSSC=dict(flip_ratio_x=0.5))
train_pipeline, val_pipeline, test_pipeline = ([
    dict(t, **__prior.get(t.type, {})) for t in _base_[f'{s}_pipeline']
    if __prior.get(t.type, {}) is not None
] for s in ('train', 'val', 'test'))
train_dataloader, val_dataloader, test_dataloader = (
    dict(dataset=dict(pipeline=p, pseudo_label_root=None))
    for p in (train_pipeline, val_pipeline, test_pipeline))
