# JS3C-Net: GT semantics + visibility (ours) -- paper Tab. 3, Oracle row: IoU
# / mIoU 57.8 / 33.7.
# = js3c-net_sem-witta-vis with the semantic oracle (GT point labels)
_base_ = ['./js3c-net_sem-witta-vis_1xb2-100e_semantickitti.py']

# prior variant (configs/README.md, "Prior variants")
__prior = dict(semantic='gt')
train_dataloader = val_dataloader = test_dataloader = dict(
    dataset=dict(prior=__prior))
