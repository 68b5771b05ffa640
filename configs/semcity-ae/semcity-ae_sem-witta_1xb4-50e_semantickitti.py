# SemCity-AE: semantic prior, WaffleIron+TTA pseudo-labels -- paper Tab. 1 (i).
# = semcity-ae_sem-witta-vis with the visibility prior off
_base_ = ['./semcity-ae_sem-witta-vis_1xb4-50e_semantickitti.py']

# prior variant (configs/README.md, "Prior variants")
__prior = dict(visibility=None)
train_dataloader = val_dataloader = test_dataloader = dict(
    dataset=dict(prior=__prior))
