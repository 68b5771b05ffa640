# JS3C-Net recipe (train.py + opt/JS3C_default_kitti.yaml): Adam lr 1e-3,
# weight decay 1e-4 (L2, torch.optim.Adam like the original);
# lr = 1e-3 * 0.7^(epoch // 10) -- exactly mmengine's StepLR(step_size=10,
# gamma=0.7) per epoch (the original's 1e-6 floor is never reached in 100
# epochs: 1e-3 * 0.7^9 = 4.0e-5); 100 epochs. Batch size 2 (the yaml) is set
# in the dataset base.
# Not reproduced: the original's BN-momentum decay (0.5 * 0.5^(epoch // 10),
# floor 0.01; our BN layers keep torch's 0.1) and its start at epoch -1
# (first epoch at lr 1.43e-3 and BN momentum 1.0, a bug); the original keeps
# the best checkpoint by segmentation mIoU, we keep the best SSC mIoU.
max_epochs = 100
optim_wrapper = dict(
    type='OptimWrapper',
    optimizer=dict(
        type='Adam', lr=1e-3, betas=(0.9, 0.999), weight_decay=1e-4))
param_scheduler = [
    dict(
        type='StepLR',
        step_size=10,
        gamma=0.7,
        by_epoch=True,
        begin=0,
        end=max_epochs),
]
train_cfg = dict(
    type='EpochBasedTrainLoop', max_epochs=max_epochs, val_interval=1)
val_cfg = dict(type='ValLoop')
test_cfg = dict(type='TestLoop')
auto_scale_lr = dict(enable=False, base_batch_size=2)
