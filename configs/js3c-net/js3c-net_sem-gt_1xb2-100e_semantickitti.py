# JS3C-Net: semantic oracle (GT point labels) -- beyond the paper tables.
# = js3c-net_sem-witta with the semantic oracle (GT point labels)
_base_ = ['./js3c-net_sem-witta_1xb2-100e_semantickitti.py']

# prior variant (configs/README.md, "Prior variants")
__prior = dict(semantic='gt')
train_dataloader = val_dataloader = test_dataloader = dict(
    dataset=dict(prior=__prior))
