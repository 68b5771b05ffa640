# SemCity-AE: semantic prior, WaffleIron pseudo-labels -- paper Tab. 1 (g).
# = semcity-ae_sem-witta with WaffleIron pseudo-labels
_base_ = ['./semcity-ae_sem-witta_1xb4-50e_semantickitti.py']

# per-point predictions of WaffleIron (sequences/XX/predictions/*.label)
pseudo_label_root = 'data/semantickitti/pseudo_labels/waffleiron'
train_dataloader = val_dataloader = test_dataloader = dict(
    dataset=dict(pseudo_label_root=pseudo_label_root))
