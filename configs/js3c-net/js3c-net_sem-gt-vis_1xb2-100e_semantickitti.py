# JS3C-Net: GT semantics + visibility (ours) -- paper Tab. 3, Oracle row: IoU
# / mIoU 57.8 / 33.7.
_base_ = [
    '../_base_/models/js3c-net.py',
    '../_base_/datasets/semantickitti_ssc-js3c_sem-gt-vis.py',
    '../_base_/schedules/js3c-net_adam-step_100e.py',
    '../_base_/default_runtime.py',
]

model = dict(num_states=21)
