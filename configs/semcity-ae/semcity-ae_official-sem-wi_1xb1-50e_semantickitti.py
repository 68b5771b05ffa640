# The SSC-Priors release's SemCity-AE + WaffleIron semantics, visibility
# 'none' (classes on occupied voxels, class-less ones 255, the rest 0).
_base_ = [
    '../_base_/models/semcity-ae.py',
    '../_base_/datasets/semantickitti_ssc-release.py',
    '../_base_/schedules/semcity-ae_adam-cosine_50e.py',
    '../_base_/default_runtime.py',
]

# prior variant (configs/README.md): the release base's prior steps, each
# dropped (None) or updated
# prior variant (configs/README.md, "Prior variants")
__prior = dict(visibility=None)
train_dataloader = dict(dataset=dict(prior=__prior))
val_dataloader = dict(dataset=dict(prior=__prior))
test_dataloader = dict(dataset=dict(prior=__prior))
