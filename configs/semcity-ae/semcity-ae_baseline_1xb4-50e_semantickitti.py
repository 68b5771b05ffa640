# SemCity-AE: vanilla input (occupancy only) -- paper Tab. 1 (f), Tab. 2, Tab.
# 3 baseline.
_base_ = [
    '../_base_/models/semcity-ae.py',
    '../_base_/datasets/semantickitti_ssc_baseline.py',
    '../_base_/schedules/semcity-ae_adam-cosine_50e.py',
    '../_base_/default_runtime.py',
]

model = dict(num_states=2)
