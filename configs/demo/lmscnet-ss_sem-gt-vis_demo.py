# LMSCNet-SS on the demo dataset with the semantic oracle (the GT point
# labels voted into the voxels) + our visibility prior, the schedule of
# lmscnet-ss_prior_demo.py (inherited) -- the demo's paper Tab. 3 "Oracle"
# row. An upper bound: it reads GT at the input.
#   python tools/train.py configs/demo/lmscnet-ss_sem-gt-vis_demo.py
# = lmscnet-ss_prior_demo with the semantic oracle (GT point labels)
_base_ = ['./lmscnet-ss_prior_demo.py']

# prior variant (configs/README.md, "Prior variants")
__prior = dict(semantic='gt')
train_dataloader = val_dataloader = test_dataloader = dict(
    dataset=dict(prior=__prior))
