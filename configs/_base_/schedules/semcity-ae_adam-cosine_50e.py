# SemCity-AE's recipe as the SSC-Priors release runs it (train.py @a6690b3):
# Adam lr 1e-4, cosine annealing over 50 epochs stepped per epoch, fp16
# autocast + GradScaler on CUDA (fp32 on a CPU-only machine), gradient
# clipping at 1.0, validation after every epoch; the paper reports the last
# epoch (epoch_50.pth). Batch size: the dataset base (the release: 1).
max_epochs = 50
optim_wrapper = dict(
    type='AmpOnCudaOptimWrapper',
    loss_scale='dynamic',
    dtype='float16',
    optimizer=dict(type='Adam', lr=1e-4, betas=(0.9, 0.999), weight_decay=0.),
    clip_grad=dict(max_norm=1.0))
param_scheduler = [
    dict(
        type='CosineAnnealingLR',
        T_max=max_epochs,
        eta_min=0.,
        by_epoch=True,
        begin=0,
        end=max_epochs),
]
train_cfg = dict(
    type='EpochBasedTrainLoop', max_epochs=max_epochs, val_interval=1)
val_cfg = dict(type='ValLoop')
test_cfg = dict(type='TestLoop')
auto_scale_lr = dict(enable=False, base_batch_size=4)
