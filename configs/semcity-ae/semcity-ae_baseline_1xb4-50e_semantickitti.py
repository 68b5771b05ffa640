# SemCity-AE: vanilla input (occupancy only) -- paper Tab. 1 (f), Tab. 2, Tab.
# 3 baseline.
# = semcity-ae_sem-witta-vis with both priors off (2 states: vanilla occupancy)
_base_ = ['./semcity-ae_sem-witta-vis_1xb4-50e_semantickitti.py']

model = dict(num_states=2)

# prior variant (configs/README.md, "Prior variants")
__prior = dict(semantic=None, visibility=None)
train_dataloader = val_dataloader = test_dataloader = dict(
    dataset=dict(prior=__prior))
