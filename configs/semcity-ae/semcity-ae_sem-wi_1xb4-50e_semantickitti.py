# SemCity-AE: semantic prior, WaffleIron pseudo-labels -- paper Tab. 1 (g).
_base_ = [
    '../_base_/models/semcity-ae.py',
    '../_base_/datasets/semantickitti_ssc.py',
    '../_base_/schedules/semcity-ae_adam-cosine_50e.py',
    '../_base_/default_runtime.py',
]

model = dict(num_states=21)

# per-point predictions of WaffleIron (sequences/XX/predictions/*.label)
pseudo_label_root = 'data/semantickitti/pseudo_labels/waffleiron'
# prior variant (configs/README.md, "Prior variants")
__dataset = dict(
    prior=dict(visibility=None), pseudo_label_root=pseudo_label_root)
train_dataloader = dict(dataset=__dataset)
val_dataloader = dict(dataset=__dataset)
test_dataloader = dict(dataset=__dataset)
