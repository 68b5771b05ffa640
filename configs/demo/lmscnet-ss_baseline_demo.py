# Baseline of the main job: LMSCNet-SS on the demo dataset WITHOUT priors
# (vanilla occupancy input, 2 states), with exactly the schedule of
# lmscnet-ss_prior_demo.py (inherited).
#   python tools/train.py configs/demo/lmscnet-ss_baseline_demo.py
_base_ = ['./lmscnet-ss_prior_demo.py']

model = dict(num_states=2)

# prior variant (configs/README.md): the base's prior steps, each dropped
# (None) or updated -- the crop stays as in the prior model
# prior variant (configs/README.md, "Prior variants")
__prior = dict(semantic=None, visibility=None)
train_dataloader = dict(dataset=dict(prior=__prior))
val_dataloader = dict(dataset=dict(prior=__prior))
test_dataloader = dict(dataset=dict(prior=__prior))
