# LMSCNet-SS: GT semantics + GT visibility (both oracles; beyond the paper
# tables).
_base_ = [
    '../_base_/models/lmscnet-ss.py',
    '../_base_/datasets/semantickitti_ssc.py',
    '../_base_/schedules/lmscnet-ss_adam-exp_80e.py',
    '../_base_/default_runtime.py',
]

model = dict(num_states=21)

# prior variant (configs/README.md, "Prior variants")
__prior = dict(semantic='gt', visibility='oracle')
train_dataloader = dict(dataset=dict(prior=__prior))
val_dataloader = dict(dataset=dict(prior=__prior))
test_dataloader = dict(dataset=dict(prior=__prior))
