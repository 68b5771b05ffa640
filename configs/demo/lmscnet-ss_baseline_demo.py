# Baseline of the main job: LMSCNet-SS on the demo dataset WITHOUT priors
# (vanilla occupancy input, 2 states), with exactly the schedule of
# lmscnet-ss_prior_demo.py (inherited).
#   python tools/train.py configs/demo/lmscnet-ss_baseline_demo.py
_base_ = ['./lmscnet-ss_prior_demo.py']

model = dict(num_states=2)

# prior variant (configs/README.md): the base's prior steps, each dropped
# (None) or updated -- the crop stays as in the prior model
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
