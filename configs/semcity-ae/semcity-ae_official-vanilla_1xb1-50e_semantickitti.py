# The SSC-Priors release's vanilla SemCity-AE (semantics 'none', visibility
# 'none': occupied voxels 1, all others 0): its released checkpoint
# semcity_ae_vanilla.pt (53.9 IoU / 16.4 mIoU).
_base_ = [
    '../_base_/models/semcity-ae.py',
    '../_base_/datasets/semantickitti_ssc-release.py',
    '../_base_/schedules/semcity-ae_adam-cosine_50e.py',
    '../_base_/default_runtime.py',
]

# prior variant (configs/README.md): the release base's prior steps, each
# dropped (None) or updated
# prior variant (configs/README.md, "Prior variants")
__prior = dict(semantic=None, visibility=None)
train_dataloader = dict(dataset=dict(prior=__prior))
val_dataloader = dict(dataset=dict(prior=__prior))
test_dataloader = dict(dataset=dict(prior=__prior))
