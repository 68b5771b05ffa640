# SSA-SC (jokester-zzz/SSA-SC, re-implemented on spconv 2): PointNet on the
# raw scan (scatter-max to BEV cells and voxels), the asymmetric sparse 3D
# encoder (its multi-scale features feed the BEV U-Net encoder), BEV 2D U-Net
# completion branch, 1x1 head -> 20 classes x 32 heights.
# The prior goes ONLY into the BEV U-Net: 32 + 32 inputs (occupancy + PointNet
# BEV features, the original) with num_states = 2, num_states x 32 + 32 with
# a prior (704 for 21 states, 128 for 3). Leaf configs set model.num_states
# (2 vanilla, 3 visibility, 21 semantics (+ visibility)). The pipeline must
# pack the raw scan: PackSSCInputs(keys=('prior', 'points', ...)).
# True 0.2 m voxels (the original's 51.2 / 255 = 0.2008 m spacing is a bug).
# Loss: CE with 1 / ln(f + 0.001) weights + Lovasz-softmax, ignore 255. As in
# the original (and the paper's runs) the segmentation branch gets no direct
# loss; point_seg_loss_weight > 0 adds a per-point CE on GT point labels
# (the point dataset bases load them as 'gt_pts_semantic_mask' in training),
# e.g. --cfg-options model.point_seg_loss_weight=1.0
model = dict(
    type='SSASC',
    num_states=21,
    num_classes=20,
    binary_baseline=True,
    class_weights='ssasc',
    ce_weight=1.0,
    lovasz_weight=1.0,
    point_seg_loss_weight=0.0,
    point_label_key='gt_pts_semantic_mask',
    dropout=0.5,
    # one-hot expansion of the index-encoded prior on the model's device
    data_preprocessor=dict(type='SSCDataPreprocessor', one_hot=True))
