# Baseline of ssa-sc_prior_demo.py: SSA-SC on the demo dataset WITHOUT priors
# (vanilla occupancy + the raw scan, 2 states: the original 32 + 32 BEV U-Net
# inputs), with exactly the schedule of ssa-sc_prior_demo.py (inherited).
#   python tools/train.py configs/demo/ssa-sc_baseline_demo.py
_base_ = ['./ssa-sc_prior_demo.py']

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
