# The SSC-Priors release's SemCity-AE + WaffleIron semantics, visibility
# 'none' (classes on occupied voxels, class-less ones 255, the rest 0).
# = semcity-ae_official-sem-wi-vis-dense with the visibility prior off
_base_ = ['./semcity-ae_official-sem-wi-vis-dense_1xb1-50e_semantickitti.py']

# prior variant (configs/README.md, "Prior variants")
__prior = dict(visibility=None)
train_dataloader = val_dataloader = test_dataloader = dict(
    dataset=dict(prior=__prior))
