# SSA-SC: semantic prior (WaffleIron+TTA pseudo-labels) + visibility (ours),
# the paper's recipe -- paper Tab. 3, WI-TTA + ours row: IoU / mIoU 59.1 /
# 28.8.
_base_ = [
    '../_base_/models/ssa-sc.py',
    '../_base_/datasets/semantickitti_ssc-pts.py',
    '../_base_/schedules/ssa-sc_adam-exp_80e.py',
    '../_base_/default_runtime.py',
]

model = dict(num_states=21)

# per-point predictions of WaffleIron+TTA (sequences/XX/predictions/*.label)
pseudo_label_root = 'data/semantickitti/pseudo_labels/waffleiron-tta'
train_dataloader = dict(dataset=dict(pseudo_label_root=pseudo_label_root))
val_dataloader = dict(dataset=dict(pseudo_label_root=pseudo_label_root))
test_dataloader = dict(dataset=dict(pseudo_label_root=pseudo_label_root))
