# SemCity-AE: the journal extension's *denoised* visibility oracle (beyond the
# ICIP tables): our ray cast, then ray-cast EMPTY voxels that GT marks
# occupied or ignored become UNKNOWN; no safety dilation, as the journal
# ran it. Not the ICIP oracle of Tab. 2 (c)/(f): that is the vis-gt config.
# = semcity-ae_vis with the journal's denoised oracle (no safety volume)
_base_ = ['./semcity-ae_vis_1xb4-50e_semantickitti.py']

# prior variant (configs/README.md, "Prior variants")
__prior = dict(visibility='denoised', margin=0)
train_dataloader = val_dataloader = test_dataloader = dict(
    dataset=dict(prior=__prior))
