# JS3C-Net: visibility prior (ours) -- beyond the paper tables.
_base_ = [
    '../_base_/models/js3c-net.py',
    '../_base_/datasets/semantickitti_ssc-js3c_vis.py',
    '../_base_/schedules/js3c-net_adam-step_100e.py',
    '../_base_/default_runtime.py',
]

model = dict(num_states=3)
