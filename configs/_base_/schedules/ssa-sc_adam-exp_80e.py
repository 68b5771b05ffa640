# SSA-SC recipe (SSC_configs/examples/SSA_SC.yaml, the paper's runs): Adam lr
# 1e-3, betas (0.9, 0.999), no weight decay; lr x 0.98 per epoch; 80 epochs.
# Batch size 2 is set in the dataset base (train_dataloader.batch_size).
max_epochs = 80
optim_wrapper = dict(
    type='OptimWrapper',
    optimizer=dict(type='Adam', lr=1e-3, betas=(0.9, 0.999), weight_decay=0.))
param_scheduler = [
    dict(
        type='ExponentialLR',
        gamma=0.98,
        by_epoch=True,
        begin=0,
        end=max_epochs),
]
train_cfg = dict(
    type='EpochBasedTrainLoop', max_epochs=max_epochs, val_interval=1)
val_cfg = dict(type='ValLoop')
test_cfg = dict(type='TestLoop')
# --auto-scale-lr scales the lr by (GPUs x batch) / base_batch_size.
auto_scale_lr = dict(enable=False, base_batch_size=2)
