# LMSCNet-SS: vanilla input (occupancy only) -- paper Tab. 1 (a), Tab. 2, Tab.
# 3 baseline.
_base_ = [
    '../_base_/models/lmscnet-ss.py',
    '../_base_/datasets/semantickitti_ssc_baseline.py',
    '../_base_/schedules/lmscnet-ss_adam-exp_80e.py',
    '../_base_/default_runtime.py',
]

model = dict(num_states=2)
