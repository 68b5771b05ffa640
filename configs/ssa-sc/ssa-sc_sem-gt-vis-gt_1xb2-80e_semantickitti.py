# SSA-SC: GT semantics + GT visibility (both oracles) -- beyond the paper
# tables.
# = ssa-sc_sem-gt-vis with the ICIP visibility oracle for ours
_base_ = ['./ssa-sc_sem-gt-vis_1xb2-80e_semantickitti.py']

# prior variant (configs/README.md, "Prior variants")
__prior = dict(visibility='oracle')
train_dataloader = val_dataloader = test_dataloader = dict(
    dataset=dict(prior=__prior))
