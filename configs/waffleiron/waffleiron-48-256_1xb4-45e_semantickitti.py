# Train WaffleIron-48-256 on SemanticKITTI under mmengine's Runner, the
# official recipe of valeoai/WaffleIron (WaffleIron-48-256__kitti.yaml):
# batch 4, AdamW lr 1e-3 / wd 3e-3, 4 warm-up epochs then cosine to 1e-5
# at epoch 45, cross-entropy + Lovasz-softmax, the official augmentations
# (configs/_base_/datasets/semantickitti_points.py; without Instance CutMix
# and PolarMix), validation every epoch by point mIoU.
#   python tools/train.py \
#       configs/waffleiron/waffleiron-48-256_1xb4-45e_semantickitti.py \
#       --cfg-options train_dataloader.dataset.data_root=ROOT \
#                     val_dataloader.dataset.data_root=ROOT
# The official run took 45 epochs of 19,130 scans on GPUs; its checkpoint
# loads into the model config below for tools/make_pseudo_labels.py.
_base_ = [
    './waffleiron-48-256_semantickitti.py',
    '../_base_/datasets/semantickitti_points.py',
    '../_base_/schedules/waffleiron_adamw-cosine_45e.py',
]

model = dict(
    data_preprocessor=dict(type='WaffleIronDataPreprocessor'),
    lovasz_weight=1.0)
