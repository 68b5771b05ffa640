# The main job (lmscnet-ss_prior_demo.py, inherited unchanged) with the
# semantic prior from the demo's own trained WaffleIron instead of the
# noise emulator: the demo's whole paper pipeline, segmentor included.
#   python tools/train.py configs/waffleiron/waffleiron-small_1xb4-30e_demo.py
#   python tools/make_pseudo_labels.py \
#       configs/waffleiron/waffleiron-small_1xb4-30e_demo.py \
#       --checkpoint work_dirs/waffleiron-small_1xb4-30e_demo/epoch_30.pth \
#       --trust-checkpoint --data-root data/sscp_demo --sequences 00 08 \
#       --out data/sscp_demo_wi
#   python tools/train.py configs/demo/lmscnet-ss_sem-wi-vis_demo.py
# Point mIoU of those pseudo-labels and the SSC result next to the
# emulator's: docs/demo_results.md.
# = lmscnet-ss_prior_demo with the demo WaffleIron's pseudo-labels
_base_ = ['./lmscnet-ss_prior_demo.py']

pseudo_label_root = 'data/sscp_demo_wi'
train_dataloader = val_dataloader = test_dataloader = dict(
    dataset=dict(pseudo_label_root=pseudo_label_root))
