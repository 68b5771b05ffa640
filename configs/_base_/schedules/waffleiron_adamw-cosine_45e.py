# WaffleIron's official SemanticKITTI schedule (WaffleIron-48-256__kitti.yaml
# and utils/scheduler.py of valeoai/WaffleIron): AdamW, lr 1e-3, weight
# decay 3e-3 on every parameter; per iteration a linear warm-up over 4
# epochs, then a cosine decay to 1e-5 at epoch 45. The official warm-up
# starts at lr 0 and reaches 1e-3 one step later than mmengine's LinearLR
# (start_factor 1e-6, end at the last warm-up step): lrs differ by at most
# 1e-3 / (warm-up steps) on the warm-up only.
warmup_epochs = 4
max_epochs = 45

optim_wrapper = dict(
    type='OptimWrapper',
    optimizer=dict(type='AdamW', lr=1e-3, weight_decay=3e-3))
param_scheduler = [
    dict(
        type='LinearLR',
        start_factor=1e-6,
        end_factor=1.0,
        by_epoch=True,
        begin=0,
        end=warmup_epochs,
        convert_to_iter_based=True),
    dict(
        type='CosineAnnealingLR',
        T_max=max_epochs - warmup_epochs,
        eta_min=1e-5,
        by_epoch=True,
        begin=warmup_epochs,
        end=max_epochs,
        convert_to_iter_based=True),
]
train_cfg = dict(
    type='EpochBasedTrainLoop', max_epochs=max_epochs, val_interval=1)
val_cfg = dict(type='ValLoop')
test_cfg = dict(type='TestLoop')
