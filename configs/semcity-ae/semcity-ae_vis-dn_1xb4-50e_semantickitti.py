# SemCity-AE: the journal extension's *denoised* visibility oracle (beyond the
# ICIP tables): our ray cast, then ray-cast EMPTY voxels that GT marks
# occupied or ignored become UNKNOWN; no safety dilation, as the journal
# ran it. Not the ICIP oracle of Tab. 2 (c)/(f): that is the vis-gt config.
_base_ = [
    '../_base_/models/semcity-ae.py',
    '../_base_/datasets/semantickitti_ssc.py',
    '../_base_/schedules/semcity-ae_adam-cosine_50e.py',
    '../_base_/default_runtime.py',
]

model = dict(num_states=3)

# prior variant (configs/README.md, "Prior variants")
__prior = dict(semantic=None, visibility='denoised', margin=0)
train_dataloader = dict(dataset=dict(prior=__prior))
val_dataloader = dict(dataset=dict(prior=__prior))
test_dataloader = dict(dataset=dict(prior=__prior))
