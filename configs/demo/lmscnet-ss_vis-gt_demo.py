# LMSCNet-SS on the demo dataset with the ICIP paper's visibility oracle
# (RaycastVisibility(mode='oracle'): every GT-empty voxel EMPTY, return
# voxels OCCUPIED, the rest UNKNOWN), the schedule of
# lmscnet-ss_prior_demo.py (inherited) -- the demo's paper Tab. 2 (c). An
# upper bound: it reads GT at the input.
#   python tools/train.py configs/demo/lmscnet-ss_vis-gt_demo.py
_base_ = ['./lmscnet-ss_prior_demo.py']

model = dict(num_states=3)

# prior variant (configs/README.md): the base's prior steps, each dropped
# (None) or updated -- the crop stays as in the prior model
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
