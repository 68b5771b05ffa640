# Baseline of the main job: LMSCNet-SS on the demo dataset WITHOUT priors
# (vanilla occupancy input, 2 states), with exactly the schedule of
# lmscnet-ss_prior_demo.py (inherited).
#   python tools/train.py configs/demo/lmscnet-ss_baseline_demo.py
_base_ = ['./lmscnet-ss_prior_demo.py']

model = dict(num_states=2)

train_pipeline = [
    dict(type='LoadLidarScan'),
    dict(type='LoadSSCTarget'),
    dict(type='BuildPriorTensor', semantic=False, visibility=False),
    dict(type='RandomFlipSSC', flip_ratio_y=0.5),
    dict(type='RandomCropSSC', crop_size={{_base_.crop_size}}),  # as prior
    dict(type='PackSSCInputs', keys=('prior', )),
]
val_pipeline = [
    dict(type='LoadLidarScan'),
    dict(type='LoadSSCTarget'),
    dict(type='BuildPriorTensor', semantic=False, visibility=False),
    dict(type='PackSSCInputs', keys=('prior', )),
]
test_pipeline = [
    dict(type='LoadLidarScan'),
    dict(type='LoadSSCTarget', allow_missing=True),
    dict(type='BuildPriorTensor', semantic=False, visibility=False),
    dict(type='PackSSCInputs', keys=('prior', )),
]
train_dataloader = dict(
    dataset=dict(pipeline=train_pipeline, pseudo_label_root=None))
val_dataloader = dict(
    dataset=dict(pipeline=val_pipeline, pseudo_label_root=None))
test_dataloader = dict(
    dataset=dict(pipeline=test_pipeline, pseudo_label_root=None))
