# JS3C-Net: semantic prior (WaffleIron pseudo-labels) + visibility (ours) --
# beyond the paper tables.
_base_ = [
    '../_base_/models/js3c-net.py',
    '../_base_/datasets/semantickitti_ssc-js3c.py',
    '../_base_/schedules/js3c-net_adam-step_100e.py',
    '../_base_/default_runtime.py',
]

model = dict(num_states=21)

# per-point predictions of WaffleIron (sequences/XX/predictions/*.label)
pseudo_label_root = 'data/semantickitti/pseudo_labels/waffleiron'
train_dataloader = dict(dataset=dict(pseudo_label_root=pseudo_label_root))
val_dataloader = dict(dataset=dict(pseudo_label_root=pseudo_label_root))
test_dataloader = dict(dataset=dict(pseudo_label_root=pseudo_label_root))
