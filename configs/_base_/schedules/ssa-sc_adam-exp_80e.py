# SSA-SC recipe (SSC_configs/examples/SSA_SC.yaml, the paper's runs): Adam lr
# 1e-3, betas (0.9, 0.999), no weight decay; lr x 0.98 per epoch; 80 epochs
# -- the LMSCNet-SS recipe, inherited; only the batch differs.
# Batch size 2 is set in the dataset base (train_dataloader.batch_size).
_base_ = ['./lmscnet-ss_adam-exp_80e.py']

# --auto-scale-lr scales the lr by (GPUs x batch) / base_batch_size.
auto_scale_lr = dict(base_batch_size=2)
