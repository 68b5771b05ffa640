# SemCity-AE: semantic prior, MinkUNet pseudo-labels -- paper Tab. 1 (h).
# = semcity-ae_sem-witta with MinkUNet pseudo-labels
_base_ = ['./semcity-ae_sem-witta_1xb4-50e_semantickitti.py']

# per-point predictions of MinkUNet (sequences/XX/predictions/*.label)
pseudo_label_root = 'data/semantickitti/pseudo_labels/minkunet'
train_dataloader = val_dataloader = test_dataloader = dict(
    dataset=dict(pseudo_label_root=pseudo_label_root))
