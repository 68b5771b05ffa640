# SSA-SC: vanilla input (no prior) -- paper Tab. 3, baseline row: IoU / mIoU
# 58.3 / 24.5 (the SSA-SC paper's numbers).
# = ssa-sc_sem-witta-vis with both priors off (2 states: vanilla occupancy)
_base_ = ['./ssa-sc_sem-witta-vis_1xb2-80e_semantickitti.py']

model = dict(num_states=2)

# prior variant (configs/README.md, "Prior variants")
__prior = dict(semantic=None, visibility=None)
train_dataloader = val_dataloader = test_dataloader = dict(
    dataset=dict(prior=__prior))
