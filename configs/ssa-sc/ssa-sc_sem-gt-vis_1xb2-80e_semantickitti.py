# SSA-SC: GT semantics + visibility (ours) -- paper Tab. 3, Oracle row: IoU /
# mIoU 59.8 / 40.1.
_base_ = [
    '../_base_/models/ssa-sc.py',
    '../_base_/datasets/semantickitti_ssc-pts_sem-gt-vis.py',
    '../_base_/schedules/ssa-sc_adam-exp_80e.py',
    '../_base_/default_runtime.py',
]

model = dict(num_states=21)
