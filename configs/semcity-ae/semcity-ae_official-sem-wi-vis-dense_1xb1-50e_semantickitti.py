# The SSC-Priors release's SemCity-AE + WaffleIron semantics + 'dense'
# visibility, trained on WaffleIron, evaluated on WaffleIron+TTA labels:
# its released checkpoint semcity_ae_wi_tta_dense.pt (57.0 IoU / 25.9 mIoU).
_base_ = [
    '../_base_/models/semcity-ae.py',
    '../_base_/datasets/semantickitti_ssc-release.py',
    '../_base_/schedules/semcity-ae_adam-cosine_50e.py',
    '../_base_/default_runtime.py',
]
