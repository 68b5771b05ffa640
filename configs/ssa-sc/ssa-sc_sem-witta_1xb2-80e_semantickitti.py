# SSA-SC: semantic prior, WaffleIron+TTA pseudo-labels -- beyond the paper
# tables.
# = ssa-sc_sem-witta-vis with the visibility prior off
_base_ = ['./ssa-sc_sem-witta-vis_1xb2-80e_semantickitti.py']

# prior variant (configs/README.md, "Prior variants")
__prior = dict(visibility=None)
train_dataloader = val_dataloader = test_dataloader = dict(
    dataset=dict(prior=__prior))
