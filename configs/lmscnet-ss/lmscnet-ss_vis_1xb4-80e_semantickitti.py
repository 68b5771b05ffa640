# LMSCNet-SS: visibility prior (ours) -- paper Tab. 2 (b).
_base_ = [
    '../_base_/models/lmscnet-ss.py',
    '../_base_/datasets/semantickitti_ssc_vis.py',
    '../_base_/schedules/lmscnet-ss_adam-exp_80e.py',
    '../_base_/default_runtime.py',
]

model = dict(num_states=3)
