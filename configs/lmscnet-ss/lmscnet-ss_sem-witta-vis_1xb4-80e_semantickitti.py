# LMSCNet-SS: semantic prior (WaffleIron+TTA pseudo-labels) + visibility (ours)
# -- paper Tab. 3 (ours).
# The bases as they are (num_states=21 is the model's default, the
# WaffleIron+TTA pseudo-labels the dataset's); the family's other
# leaves inherit this file and change one thing.
_base_ = [
    '../_base_/models/lmscnet-ss.py',
    '../_base_/datasets/semantickitti_ssc.py',
    '../_base_/schedules/lmscnet-ss_adam-exp_80e.py',
    '../_base_/default_runtime.py',
]
