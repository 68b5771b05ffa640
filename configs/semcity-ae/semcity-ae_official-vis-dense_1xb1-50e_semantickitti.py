# The SSC-Priors release's SemCity-AE + 'dense' visibility, semantics 'none'
# (occupied 1, ray-crossed 0, the rest 255).
# = semcity-ae_official-sem-wi-vis-dense with the semantic prior off
_base_ = ['./semcity-ae_official-sem-wi-vis-dense_1xb1-50e_semantickitti.py']

# prior variant (configs/README.md, "Prior variants")
__prior = dict(semantic=None)
train_dataloader = val_dataloader = test_dataloader = dict(
    dataset=dict(prior=__prior))
