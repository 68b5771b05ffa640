# JS3C-Net: semantic prior (WaffleIron+TTA pseudo-labels) + visibility (ours),
# the paper's recipe -- paper Tab. 3, WI-TTA + ours row: IoU / mIoU 56.7 /
# 24.7.
# The bases as they are (num_states=21 is the model's default, the
# WaffleIron+TTA pseudo-labels the dataset's); the family's other
# leaves inherit this file and change one thing.
_base_ = [
    '../_base_/models/js3c-net.py',
    '../_base_/datasets/semantickitti_ssc-js3c.py',
    '../_base_/schedules/js3c-net_adam-step_100e.py',
    '../_base_/default_runtime.py',
]
