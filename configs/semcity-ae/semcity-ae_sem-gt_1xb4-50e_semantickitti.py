# SemCity-AE: semantic oracle (GT point labels) -- paper Tab. 1 (j).
# = semcity-ae_sem-witta with the semantic oracle (GT point labels)
_base_ = ['./semcity-ae_sem-witta_1xb4-50e_semantickitti.py']

# prior variant (configs/README.md, "Prior variants")
__prior = dict(semantic='gt')
train_dataloader = val_dataloader = test_dataloader = dict(
    dataset=dict(prior=__prior))
