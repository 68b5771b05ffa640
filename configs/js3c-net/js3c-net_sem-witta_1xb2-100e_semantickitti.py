# JS3C-Net: semantic prior, WaffleIron+TTA pseudo-labels -- beyond the paper
# tables.
_base_ = [
    '../_base_/models/js3c-net.py',
    '../_base_/datasets/semantickitti_ssc-js3c.py',
    '../_base_/schedules/js3c-net_adam-step_100e.py',
    '../_base_/default_runtime.py',
]

# semantics without visibility: no EMPTY channel in the completion input
model = dict(num_states=21, visibility_prior=False)

# per-point predictions of WaffleIron+TTA (sequences/XX/predictions/*.label)
pseudo_label_root = 'data/semantickitti/pseudo_labels/waffleiron-tta'
# prior variant (configs/README.md, "Prior variants")
__dataset = dict(
    prior=dict(visibility=None), pseudo_label_root=pseudo_label_root)
train_dataloader = dict(dataset=__dataset)
val_dataloader = dict(dataset=__dataset)
test_dataloader = dict(dataset=__dataset)
