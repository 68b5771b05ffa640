# SSA-SC: visibility prior (ours) -- beyond the paper tables.
# = ssa-sc_sem-witta-vis with the semantic prior off (3 states)
_base_ = ['./ssa-sc_sem-witta-vis_1xb2-80e_semantickitti.py']

model = dict(num_states=3)

# prior variant (configs/README.md, "Prior variants")
__prior = dict(semantic=None)
train_dataloader = val_dataloader = test_dataloader = dict(
    dataset=dict(prior=__prior))
