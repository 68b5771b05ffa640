# SemCity-AE: visibility oracle (GT) -- paper Tab. 2 (f).
_base_ = [
    '../_base_/models/semcity-ae.py',
    '../_base_/datasets/semantickitti_ssc_vis-gt.py',
    '../_base_/schedules/semcity-ae_adam-cosine_50e.py',
    '../_base_/default_runtime.py',
]

model = dict(num_states=3)
