# SSA-SC: semantic prior, WaffleIron pseudo-labels -- beyond the paper tables.
# = ssa-sc_sem-witta with WaffleIron pseudo-labels
_base_ = ['./ssa-sc_sem-witta_1xb2-80e_semantickitti.py']

# per-point predictions of WaffleIron (sequences/XX/predictions/*.label)
pseudo_label_root = 'data/semantickitti/pseudo_labels/waffleiron'
train_dataloader = val_dataloader = test_dataloader = dict(
    dataset=dict(pseudo_label_root=pseudo_label_root))
