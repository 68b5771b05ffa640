# LMSCNet-SS on the demo dataset with the visibility prior only (3 states:
# OCCUPIED, EMPTY, UNKNOWN), the schedule of lmscnet-ss_prior_demo.py
# (inherited) -- the demo's paper Tab. 2 (b).
#   python tools/train.py configs/demo/lmscnet-ss_vis_demo.py
# = lmscnet-ss_prior_demo with the semantic prior off
_base_ = ['./lmscnet-ss_prior_demo.py']

model = dict(num_states=3)

# prior variant (configs/README.md, "Prior variants")
__prior = dict(semantic=None)
train_dataloader = val_dataloader = test_dataloader = dict(
    dataset=dict(prior=__prior))
