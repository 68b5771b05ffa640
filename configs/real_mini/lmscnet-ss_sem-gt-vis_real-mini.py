# LMSCNet-SS, the semantic oracle (GT point labels) + our visibility prior,
# on real SemanticKITTI scans: the
# semantickitti_mini sample (first 10 scans of sequences 00-03) with SSC
# targets built by tools/make_ssc_labels.py from those 10 scans
# (docs/ssc_labels.md#real-data-mini-benchmark):
#   python tools/make_ssc_labels.py ../shared/data/semantickitti_mini \
#       --sequences 00 01 02 03 --out data/real_mini --dense --link-inputs
#   python tools/train.py configs/real_mini/lmscnet-ss_sem-gt-vis_real-mini.py
# Train 00-02 (30 frames), validate on 03 (10 frames). Everything else --
# model, crops, schedule -- is the demo config's (CPU budget, 90 epochs).
_base_ = ['../demo/lmscnet-ss_sem-gt-vis_demo.py']

data_root = 'data/real_mini'
demo_data = None  # real data: never generate the demo tree
# the original LMSCNet init (the demo's default-init deviation is not
# inherited; the real-data table was measured with the original init)
model = dict(init_cfg=None)
# the tool writes the v1.1 layout by default (z_offset=0); no segmentor
__dataset = dict(data_root=data_root, z_offset=0, pseudo_label_root=None)
train_dataloader = dict(dataset=dict(__dataset, sequences=['00', '01', '02']))
val_dataloader = test_dataloader = dict(
    dataset=dict(__dataset, sequences=['03']))
