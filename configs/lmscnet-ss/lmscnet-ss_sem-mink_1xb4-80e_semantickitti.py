# LMSCNet-SS: semantic prior, MinkUNet pseudo-labels -- paper Tab. 1 (c).
# = lmscnet-ss_sem-witta with MinkUNet pseudo-labels
_base_ = ['./lmscnet-ss_sem-witta_1xb4-80e_semantickitti.py']

# per-point predictions of MinkUNet (sequences/XX/predictions/*.label)
pseudo_label_root = 'data/semantickitti/pseudo_labels/minkunet'
train_dataloader = val_dataloader = test_dataloader = dict(
    dataset=dict(pseudo_label_root=pseudo_label_root))
