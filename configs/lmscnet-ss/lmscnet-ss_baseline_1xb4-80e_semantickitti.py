# LMSCNet-SS: vanilla input (occupancy only) -- paper Tab. 1 (a), Tab. 2, Tab.
# 3 baseline.
# = lmscnet-ss_sem-witta-vis with both priors off (2 states: vanilla occupancy)
_base_ = ['./lmscnet-ss_sem-witta-vis_1xb4-80e_semantickitti.py']

model = dict(num_states=2)

# prior variant (configs/README.md, "Prior variants")
__prior = dict(semantic=None, visibility=None)
train_dataloader = val_dataloader = test_dataloader = dict(
    dataset=dict(prior=__prior))
