# LMSCNet-SS on the demo dataset with the semantic prior only (the emulated
# segmentor's labels, 21 states), the schedule of lmscnet-ss_prior_demo.py
# (inherited) -- the demo's paper Tab. 1 (b). No rays in the input, so it
# flips x and y as the original LMSCNet does.
#   python tools/train.py configs/demo/lmscnet-ss_sem_demo.py
_base_ = ['./lmscnet-ss_prior_demo.py']

data_root = 'data/sscp_demo'
model = dict(num_states=21)

# prior variant (configs/README.md): the base's prior steps, each dropped
# (None) or updated -- the crop stays as in the prior model
__prior = dict(
    RaycastVisibility=None,
    BuildPriorTensor=dict(visibility=False),
    RandomFlipSSC=dict(flip_ratio_x=0.5))
train_pipeline, val_pipeline, test_pipeline = ([
    dict(t, **__prior.get(t.type, {})) for t in _base_[f'{s}_pipeline']
    if __prior.get(t.type, {}) is not None
] for s in ('train', 'val', 'test'))
train_dataloader, val_dataloader, test_dataloader = (
    dict(dataset=dict(pipeline=p, pseudo_label_root=data_root))
    for p in (train_pipeline, val_pipeline, test_pipeline))
