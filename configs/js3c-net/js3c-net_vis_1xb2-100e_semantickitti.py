# JS3C-Net: visibility prior (ours) -- beyond the paper tables.
# = js3c-net_sem-witta-vis with the semantic prior off (3 states)
_base_ = ['./js3c-net_sem-witta-vis_1xb2-100e_semantickitti.py']

model = dict(num_states=3)

# prior variant (configs/README.md, "Prior variants")
__prior = dict(semantic=None)
train_dataloader = val_dataloader = test_dataloader = dict(
    dataset=dict(prior=__prior))
