# LMSCNet-SS, the semantic oracle (GT point labels) + the multi-frame
# visibility prior (docs/multi_frame.md: the free space of the 4 previous
# scans, stride 1, causal; moving='semantic' on the oracle labels), on the
# real semantickitti_mini sample. Val track only (one scan per prediction
# is the test rule). Everything else is lmscnet-ss_sem-gt-vis_real-mini.py.
#   python tools/make_ssc_labels.py ../shared/data/semantickitti_mini \
#       --sequences 00 01 02 03 --out data/real_mini --dense --link-inputs
#   python tools/train.py \
#       configs/real_mini/lmscnet-ss_sem-gt-vis-mf4_real-mini.py
_base_ = ['./lmscnet-ss_sem-gt-vis_real-mini.py']

__prior = dict(multi_frame=dict(num_past=4, stride=1, moving='semantic'))
train_dataloader = dict(dataset=dict(prior=__prior))
val_dataloader = dict(dataset=dict(prior=__prior))
test_dataloader = dict(dataset=dict(prior=__prior))
