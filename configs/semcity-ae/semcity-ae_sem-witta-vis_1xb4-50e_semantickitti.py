# SemCity-AE: semantic prior (WaffleIron+TTA pseudo-labels) + visibility (ours)
# -- paper Tab. 3 (ours).
# The bases as they are (num_states=21 is the model's default, the
# WaffleIron+TTA pseudo-labels the dataset's); the family's other
# leaves inherit this file and change one thing.
_base_ = [
    '../_base_/models/semcity-ae.py',
    '../_base_/datasets/semantickitti_ssc.py',
    '../_base_/schedules/semcity-ae_adam-cosine_50e.py',
    '../_base_/default_runtime.py',
]
