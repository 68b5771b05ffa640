# SemCity-AE: GT semantics + visibility (ours) -- paper Tab. 3, Oracle row.
# = semcity-ae_sem-witta-vis with the semantic oracle (GT point labels)
_base_ = ['./semcity-ae_sem-witta-vis_1xb4-50e_semantickitti.py']

# prior variant (configs/README.md, "Prior variants")
__prior = dict(semantic='gt')
train_dataloader = val_dataloader = test_dataloader = dict(
    dataset=dict(prior=__prior))
