# LMSCNet-SS on the demo dataset with the visibility prior only (3 states:
# OCCUPIED, EMPTY, UNKNOWN), the schedule of lmscnet-ss_prior_demo.py
# (inherited) -- the demo's paper Tab. 2 (b).
#   python tools/train.py configs/demo/lmscnet-ss_vis_demo.py
_base_ = ['./lmscnet-ss_prior_demo.py']

model = dict(num_states=3)

# prior variant (configs/README.md): the base's prior steps, each dropped
# (None) or updated -- the crop stays as in the prior model
__prior = dict(LoadPseudoLabels=None, BuildPriorTensor=dict(semantic=False))
train_pipeline, val_pipeline, test_pipeline = ([
    dict(t, **__prior.get(t.type, {})) for t in _base_[f'{s}_pipeline']
    if __prior.get(t.type, {}) is not None
] for s in ('train', 'val', 'test'))
train_dataloader, val_dataloader, test_dataloader = (
    dict(dataset=dict(pipeline=p, pseudo_label_root=None))
    for p in (train_pipeline, val_pipeline, test_pipeline))
