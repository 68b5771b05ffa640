# Baseline of ssa-sc_prior_demo.py: SSA-SC on the demo dataset WITHOUT priors
# (vanilla occupancy + the raw scan, 2 states: the original 32 + 32 BEV U-Net
# inputs), with exactly the schedule of ssa-sc_prior_demo.py (inherited).
#   python tools/train.py configs/demo/ssa-sc_baseline_demo.py
# = ssa-sc_prior_demo with both priors off
_base_ = ['./ssa-sc_prior_demo.py']

model = dict(num_states=2)

# prior variant (configs/README.md, "Prior variants")
__prior = dict(semantic=None, visibility=None)
train_dataloader = val_dataloader = test_dataloader = dict(
    dataset=dict(prior=__prior))
