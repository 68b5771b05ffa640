# SemCity-AE: semantic prior, WaffleIron pseudo-labels -- paper Tab. 1 (g).
_base_ = [
    '../_base_/models/semcity-ae.py',
    '../_base_/datasets/semantickitti_ssc_sem.py',
    '../_base_/schedules/semcity-ae_adam-cosine_50e.py',
    '../_base_/default_runtime.py',
]

model = dict(num_states=21)

# per-point predictions of WaffleIron (sequences/XX/predictions/*.label)
pseudo_label_root = 'data/semantickitti/pseudo_labels/waffleiron'
train_dataloader = dict(dataset=dict(pseudo_label_root=pseudo_label_root))
val_dataloader = dict(dataset=dict(pseudo_label_root=pseudo_label_root))
test_dataloader = dict(dataset=dict(pseudo_label_root=pseudo_label_root))
