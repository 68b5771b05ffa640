# LMSCNet-SS on the demo dataset with the semantic prior only (the emulated
# segmentor's labels, 21 states), the schedule of lmscnet-ss_prior_demo.py
# (inherited) -- the demo's paper Tab. 1 (b). No rays in the input, so it
# flips x and y as the original LMSCNet does.
#   python tools/train.py configs/demo/lmscnet-ss_sem_demo.py
# = lmscnet-ss_prior_demo with the visibility prior off
_base_ = ['./lmscnet-ss_prior_demo.py']

# prior variant (configs/README.md, "Prior variants")
__prior = dict(visibility=None)
train_dataloader = val_dataloader = test_dataloader = dict(
    dataset=dict(prior=__prior))
