# JS3C-Net: semantic oracle (GT point labels) -- beyond the paper tables.
_base_ = [
    '../_base_/models/js3c-net.py',
    '../_base_/datasets/semantickitti_ssc-js3c.py',
    '../_base_/schedules/js3c-net_adam-step_100e.py',
    '../_base_/default_runtime.py',
]

# semantics without visibility: no EMPTY channel in the completion input
model = dict(num_states=21, visibility_prior=False)

# prior variant (configs/README.md, "Prior variants")
__prior = dict(semantic='gt', visibility=None)
train_dataloader = dict(dataset=dict(prior=__prior))
val_dataloader = dict(dataset=dict(prior=__prior))
test_dataloader = dict(dataset=dict(prior=__prior))
