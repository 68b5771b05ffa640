# The product card's command -- SSA-SC with the paper's input priors on
# SemanticKITTI:
#   python tools/train.py configs/ssasc_prior.py
# = ssa-sc/ssa-sc_sem-witta-vis_1xb2-80e_semantickitti.py (inherited as is):
# semantic prior from WaffleIron+TTA pseudo-labels + visibility prior (ours,
# dense markers every 0.2 m, 5x5x5 safety volume) in the BEV completion
# U-Net (704 input channels), the SSA-SC recipe (Adam 1e-3, lr x 0.98 per
# epoch, 80 epochs, batch 2). Paper Tab. 3: 24.5 -> 28.8 mIoU (SemanticKITTI
# val).
#
# Data (see configs/README.md): data_root = 'data/semantickitti/dataset'
# (sequences/XX/{velodyne,labels,voxels}), pseudo-labels under
# 'data/semantickitti/pseudo_labels/waffleiron-tta/sequences/XX/predictions'.
# Elsewhere: --cfg-options train_dataloader.dataset.data_root=DIR
# val_dataloader.dataset.data_root=DIR test_dataloader.dataset.data_root=DIR
# (and *.dataset.pseudo_label_root=PL), or try the built-in demo data with
# configs/demo/ssa-sc_prior_demo.py.
_base_ = ['./ssa-sc/ssa-sc_sem-witta-vis_1xb2-80e_semantickitti.py']
