# SSA-SC: visibility prior (ours) -- beyond the paper tables.
_base_ = [
    '../_base_/models/ssa-sc.py',
    '../_base_/datasets/semantickitti_ssc-pts_vis.py',
    '../_base_/schedules/ssa-sc_adam-exp_80e.py',
    '../_base_/default_runtime.py',
]

model = dict(num_states=3)
