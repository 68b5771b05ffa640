# JS3C-Net: GT semantics + GT visibility (both oracles) -- beyond the paper
# tables.
# = js3c-net_sem-gt-vis with the ICIP visibility oracle for ours
_base_ = ['./js3c-net_sem-gt-vis_1xb2-100e_semantickitti.py']

# prior variant (configs/README.md, "Prior variants")
__prior = dict(visibility='oracle')
train_dataloader = val_dataloader = test_dataloader = dict(
    dataset=dict(prior=__prior))
