# LMSCNet-SS on the demo dataset with both priors, the visibility prior made
# multi-frame (docs/multi_frame.md): the free space of the 4 previous scans
# (stride 1, causal) added where the current scan left voxels UNKNOWN, past
# free space suppressed around the current points of movable classes of the
# semantic prior (moving='semantic'). Val track only: SemanticKITTI's test
# rule is one scan per prediction. Everything else is the main job's
# (lmscnet-ss_prior_demo.py), on a demo tree that also holds the scans of
# the frames between the voxel frames (write_all_scans: the default tree
# keeps every 5th scan only); its voxel files equal the default tree's.
#   python tools/train.py configs/demo/lmscnet-ss_prior-mf4_demo.py
# = lmscnet-ss_prior_demo with the multi-frame ray cast on the all-scans tree
_base_ = ['./lmscnet-ss_prior_demo.py']

data_root = 'data/sscp_demo_all-scans'
demo_data = dict(root=data_root, write_all_scans=True)

__dataset = dict(
    prior=dict(multi_frame=dict(num_past=4, stride=1, moving='semantic')),
    data_root=data_root,
    pseudo_label_root=data_root)
train_dataloader = val_dataloader = test_dataloader = dict(dataset=__dataset)
