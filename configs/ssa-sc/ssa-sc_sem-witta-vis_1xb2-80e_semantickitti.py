# SSA-SC: semantic prior (WaffleIron+TTA pseudo-labels) + visibility (ours),
# the paper's recipe -- paper Tab. 3, WI-TTA + ours row: IoU / mIoU 59.1 /
# 28.8.
# The bases as they are (num_states=21 is the model's default, the
# WaffleIron+TTA pseudo-labels the dataset's); the family's other
# leaves inherit this file and change one thing.
_base_ = [
    '../_base_/models/ssa-sc.py',
    '../_base_/datasets/semantickitti_ssc-pts.py',
    '../_base_/schedules/ssa-sc_adam-exp_80e.py',
    '../_base_/default_runtime.py',
]
