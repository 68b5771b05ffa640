# JS3C-Net: semantic prior, WaffleIron+TTA pseudo-labels -- beyond the paper
# tables.
# = js3c-net_sem-witta-vis with the visibility prior off
_base_ = ['./js3c-net_sem-witta-vis_1xb2-100e_semantickitti.py']

# semantics without visibility: no EMPTY channel in the completion input
model = dict(visibility_prior=False)

# prior variant (configs/README.md, "Prior variants")
__prior = dict(visibility=None)
train_dataloader = val_dataloader = test_dataloader = dict(
    dataset=dict(prior=__prior))
