# Baseline of ssa-sc_prior_demo.py: SSA-SC on the demo dataset WITHOUT priors
# (vanilla occupancy + the raw scan, 2 states: the original 32 + 32 BEV U-Net
# inputs), with exactly the schedule of ssa-sc_prior_demo.py (inherited).
#   python tools/train.py configs/demo/ssa-sc_baseline_demo.py
_base_ = ['./ssa-sc_prior_demo.py']

model = dict(num_states=2)

gt_point_labels = dict(
    type='KeyMapper',
    mapping=dict(pts_semantic_mask='gt_pts_semantic_mask'),
    auto_remap=True,
    transforms=[dict(type='sscp.LoadPseudoLabels', source='gt')])
pack_keys = ('prior', 'points', 'gt_pts_semantic_mask')

train_pipeline = [
    dict(type='LoadLidarScan'),
    dict(type='LoadSSCTarget'),
    gt_point_labels,
    dict(type='BuildPriorTensor', semantic=False, visibility=False),
    dict(type='RandomFlipSSC', flip_ratio_y=0.5),
    dict(type='PackSSCInputs', keys=pack_keys),
]
val_pipeline = [
    dict(type='LoadLidarScan'),
    dict(type='LoadSSCTarget'),
    dict(type='BuildPriorTensor', semantic=False, visibility=False),
    dict(type='PackSSCInputs', keys=pack_keys),
]
test_pipeline = [
    dict(type='LoadLidarScan'),
    dict(type='LoadSSCTarget', allow_missing=True),
    dict(type='BuildPriorTensor', semantic=False, visibility=False),
    dict(type='PackSSCInputs', keys=pack_keys),
]
train_dataloader = dict(
    dataset=dict(pipeline=train_pipeline, pseudo_label_root=None))
val_dataloader = dict(
    dataset=dict(pipeline=val_pipeline, pseudo_label_root=None))
test_dataloader = dict(
    dataset=dict(pipeline=test_pipeline, pseudo_label_root=None))
