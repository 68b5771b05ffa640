# LMSCNet-SS on the demo dataset with the visibility prior only (3 states:
# OCCUPIED, EMPTY, UNKNOWN), the schedule of lmscnet-ss_prior_demo.py
# (inherited) -- the demo's paper Tab. 2 (b).
#   python tools/train.py configs/demo/lmscnet-ss_vis_demo.py
_base_ = ['./lmscnet-ss_prior_demo.py']

model = dict(num_states=3)

# prior variant (configs/README.md): the base's prior steps, each dropped
# (None) or updated -- the crop stays as in the prior model
# prior variant (configs/README.md, "Prior variants")
__prior = dict(semantic=None)
train_dataloader = dict(dataset=dict(prior=__prior))
val_dataloader = dict(dataset=dict(prior=__prior))
test_dataloader = dict(dataset=dict(prior=__prior))
