# The SSC-Priors release's vanilla SemCity-AE (semantics 'none', visibility
# 'none': occupied voxels 1, all others 0): its released checkpoint
# semcity_ae_vanilla.pt (53.9 IoU / 16.4 mIoU).
# = semcity-ae_official-sem-wi-vis-dense with both priors off
_base_ = ['./semcity-ae_official-sem-wi-vis-dense_1xb1-50e_semantickitti.py']

# prior variant (configs/README.md, "Prior variants")
__prior = dict(semantic=None, visibility=None)
train_dataloader = val_dataloader = test_dataloader = dict(
    dataset=dict(prior=__prior))
