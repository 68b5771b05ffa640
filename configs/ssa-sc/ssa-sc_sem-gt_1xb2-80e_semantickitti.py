# SSA-SC: semantic oracle (GT point labels) -- beyond the paper tables.
# = ssa-sc_sem-witta with the semantic oracle (GT point labels)
_base_ = ['./ssa-sc_sem-witta_1xb2-80e_semantickitti.py']

# prior variant (configs/README.md, "Prior variants")
__prior = dict(semantic='gt')
train_dataloader = val_dataloader = test_dataloader = dict(
    dataset=dict(prior=__prior))
