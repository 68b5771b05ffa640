# LMSCNet-SS, no prior (vanilla occupancy), x and y flips as the original,
# on real SemanticKITTI scans: the
# semantickitti_mini sample (first 10 scans of sequences 00-03) with SSC
# targets built by tools/make_ssc_labels.py from those 10 scans
# (docs/ssc_labels.md#real-data-mini-benchmark):
#   python tools/make_ssc_labels.py ../shared/data/semantickitti_mini \
#       --sequences 00 01 02 03 --out data/real_mini --dense --link-inputs
#   python tools/train.py configs/real_mini/lmscnet-ss_baseline_real-mini.py
# = lmscnet-ss_vis_real-mini with the visibility prior off (= the demo's
# lmscnet-ss_baseline_demo.py on the real data, the same split and schedule)
_base_ = ['./lmscnet-ss_vis_real-mini.py']

model = dict(num_states=2)

# prior variant (configs/README.md, "Prior variants")
__prior = dict(visibility=None)
train_dataloader = val_dataloader = test_dataloader = dict(
    dataset=dict(prior=__prior))
