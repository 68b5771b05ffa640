# JS3C-Net: vanilla input (no prior) -- paper Tab. 3, baseline row: IoU / mIoU
# 57.0 / 24.0 (the JS3C-Net paper's numbers).
# = js3c-net_sem-witta-vis with both priors off (2 states: vanilla occupancy)
_base_ = ['./js3c-net_sem-witta-vis_1xb2-100e_semantickitti.py']

model = dict(num_states=2)

# prior variant (configs/README.md, "Prior variants")
__prior = dict(semantic=None, visibility=None)
train_dataloader = val_dataloader = test_dataloader = dict(
    dataset=dict(prior=__prior))
