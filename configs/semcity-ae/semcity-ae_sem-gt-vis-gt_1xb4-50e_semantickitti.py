# SemCity-AE: GT semantics + GT visibility (both oracles; beyond the paper
# tables).
# = semcity-ae_sem-gt-vis with the ICIP visibility oracle for ours
_base_ = ['./semcity-ae_sem-gt-vis_1xb4-50e_semantickitti.py']

# prior variant (configs/README.md, "Prior variants")
__prior = dict(visibility='oracle')
train_dataloader = val_dataloader = test_dataloader = dict(
    dataset=dict(prior=__prior))
