# SSA-SC: semantic prior, WaffleIron pseudo-labels -- beyond the paper tables.
_base_ = [
    '../_base_/models/ssa-sc.py',
    '../_base_/datasets/semantickitti_ssc-pts_sem.py',
    '../_base_/schedules/ssa-sc_adam-exp_80e.py',
    '../_base_/default_runtime.py',
]

model = dict(num_states=21)

# per-point predictions of WaffleIron (sequences/XX/predictions/*.label)
pseudo_label_root = 'data/semantickitti/pseudo_labels/waffleiron'
train_dataloader = dict(dataset=dict(pseudo_label_root=pseudo_label_root))
val_dataloader = dict(dataset=dict(pseudo_label_root=pseudo_label_root))
test_dataloader = dict(dataset=dict(pseudo_label_root=pseudo_label_root))
