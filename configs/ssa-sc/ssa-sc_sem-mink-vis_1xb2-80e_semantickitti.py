# SSA-SC: semantic prior (MinkUNet pseudo-labels) + visibility (ours) --
# beyond the paper tables.
# = ssa-sc_sem-witta-vis with MinkUNet pseudo-labels
_base_ = ['./ssa-sc_sem-witta-vis_1xb2-80e_semantickitti.py']

# per-point predictions of MinkUNet (sequences/XX/predictions/*.label)
pseudo_label_root = 'data/semantickitti/pseudo_labels/minkunet'
train_dataloader = val_dataloader = test_dataloader = dict(
    dataset=dict(pseudo_label_root=pseudo_label_root))
