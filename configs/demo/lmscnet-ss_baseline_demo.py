# Baseline of the main job: LMSCNet-SS on the demo dataset WITHOUT priors
# (vanilla occupancy input, 2 states), with exactly the schedule of
# lmscnet-ss_prior_demo.py (inherited).
#   python tools/train.py configs/demo/lmscnet-ss_baseline_demo.py
# = lmscnet-ss_prior_demo with both priors off (the crop stays)
_base_ = ['./lmscnet-ss_prior_demo.py']

model = dict(num_states=2)

# prior variant (configs/README.md, "Prior variants")
__prior = dict(semantic=None, visibility=None)
train_dataloader = val_dataloader = test_dataloader = dict(
    dataset=dict(prior=__prior))
