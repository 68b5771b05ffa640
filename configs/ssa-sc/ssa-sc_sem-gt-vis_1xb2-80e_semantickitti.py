# SSA-SC: GT semantics + visibility (ours) -- paper Tab. 3, Oracle row: IoU /
# mIoU 59.8 / 40.1.
# = ssa-sc_sem-witta-vis with the semantic oracle (GT point labels)
_base_ = ['./ssa-sc_sem-witta-vis_1xb2-80e_semantickitti.py']

# prior variant (configs/README.md, "Prior variants")
__prior = dict(semantic='gt')
train_dataloader = val_dataloader = test_dataloader = dict(
    dataset=dict(prior=__prior))
