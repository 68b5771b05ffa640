# JS3C-Net (yanx27/JS3C-Net, re-implemented on spconv 2 in place of
# SparseConvNet): point-level sparse segmentation U-Net (remission input),
# point -> voxel feature pooling, SSCNet-style dense completion head at half
# resolution, point-voxel interaction (kNN), x2 upsampling; loss = the
# uncertainty-weighted sum of the per-point segmentation CE (GT point labels,
# 'gt_pts_semantic_mask') and the completion CE, (max/f)^(1/3) weights.
# Priors (paper Sec. 3.1): semantic = one-hot pseudo-labels
# ('pts_semantic_mask', 19 channels) concatenated to the per-point input;
# visibility = one extra completion-input channel, 1 where the prior's state
# is EMPTY. Both follow from model.num_states (2 vanilla, 3 visibility, 21
# semantics + visibility); semantics without visibility set
# visibility_prior=False. No "+1 on z": z comes from the dataset's z_offset.
# The yaml of the original (scale 10, plain blocks) is the default; its
# released args.txt used seg_scale=20, residual_blocks=True.
model = dict(
    type='JS3CNet',
    num_states=21,
    num_classes=20,
    semantic_prior=None,  # None: from num_states
    visibility_prior=None,
    pseudo_label_channels=19,
    num_seg_classes=19,
    seg_scale=10.0,
    residual_blocks=False,
    seg_augment=True,  # per-scan rotation / flip of the segmentation coords
    uncertainty_loss=True,
    seg_class_weights='js3c',
    ssc_class_weights='js3c',
    seg_label_key='gt_pts_semantic_mask',
    pseudo_label_key='pts_semantic_mask',
    # JS3C-Net reads state indices (EMPTY mask): no one-hot expansion
    data_preprocessor=dict(type='SSCDataPreprocessor', one_hot=False))
