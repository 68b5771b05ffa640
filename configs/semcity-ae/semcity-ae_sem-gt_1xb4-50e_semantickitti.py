# SemCity-AE: semantic oracle (GT point labels) -- paper Tab. 1 (j).
_base_ = [
    '../_base_/models/semcity-ae.py',
    '../_base_/datasets/semantickitti_ssc_sem-gt.py',
    '../_base_/schedules/semcity-ae_adam-cosine_50e.py',
    '../_base_/default_runtime.py',
]

model = dict(num_states=21)
