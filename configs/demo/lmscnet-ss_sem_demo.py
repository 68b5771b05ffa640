# LMSCNet-SS on the demo dataset with the semantic prior only (the emulated
# segmentor's labels, 21 states), the schedule of lmscnet-ss_prior_demo.py
# (inherited) -- the demo's paper Tab. 1 (b). No rays in the input, so it
# flips x and y as the original LMSCNet does.
#   python tools/train.py configs/demo/lmscnet-ss_sem_demo.py
_base_ = ['./lmscnet-ss_prior_demo.py']

data_root = 'data/sscp_demo'
model = dict(num_states=21)

# prior variant (configs/README.md): the base's prior steps, each dropped
# (None) or updated -- the crop stays as in the prior model
# prior variant (configs/README.md, "Prior variants")
__dataset = dict(prior=dict(visibility=None), pseudo_label_root=data_root)
train_dataloader = dict(dataset=__dataset)
val_dataloader = dict(dataset=__dataset)
test_dataloader = dict(dataset=__dataset)
