# LMSCNet-SS: semantic oracle (GT point labels) -- paper Tab. 1 (e).
# = lmscnet-ss_sem-witta with the semantic oracle (GT point labels)
_base_ = ['./lmscnet-ss_sem-witta_1xb4-80e_semantickitti.py']

# prior variant (configs/README.md, "Prior variants")
__prior = dict(semantic='gt')
train_dataloader = val_dataloader = test_dataloader = dict(
    dataset=dict(prior=__prior))
