# The built-in synthetic demo dataset (sscp_plugin.demo), laid out
# like SemanticKITTI: sequences/00 (train) and sequences/08 (val), each with
# velodyne/, labels/, voxels/ and predictions/ (an emulated segmentor's
# per-point labels, uint32 raw ids -- the WaffleIron/Pointcept format).
# Pipelines: the full recipe of semantickitti_ssc.py (pseudo-labels read
# with source='label' from the demo's own predictions/ + visibility).
_base_ = ['./semantickitti_ssc.py']

data_root = 'data/sscp_demo'
# tools/train.py and tools/test.py generate the demo tree first if it is
# missing (sscp_plugin.cli.demo_data.prepare_demo_data ->
# ensure_demo_data(root, **kwargs)); extra keys are passed to the generator.
# Disable with --cfg-options demo_data=None.
demo_data = dict(root=data_root)

# Training on crops keeps the dense backbone within a CPU budget; the priors
# are computed on the full grid first (the rays start at the sensor), and
# validation/test run on the full 256 x 256 x 32 grid.
crop_size = (48, 48, 32)  # 9.6 m x 9.6 m; 4 crops per step (batch_size)

# the demo data follows the v1.1 convention; its own predictions/ tree
__dataset = dict(data_root=data_root, z_offset=0, pseudo_label_root=data_root)
train_dataloader = dict(
    batch_size=4,
    num_workers=0,
    persistent_workers=False,
    dataset=dict(
        __dataset,
        sequences=['00'],
        # 24 frames x 90 epochs: read, ray-cast and vote each frame once;
        # the flip and the crop still draw every time (same training)
        memory_cache=dict(),
        # the crop goes last, right before packing
        post_pipeline=[
            dict(type='RandomCropSSC', crop_size=crop_size),
            *_base_.train_dataloader.dataset.post_pipeline
        ]))
val_dataloader = test_dataloader = dict(
    batch_size=1,
    num_workers=0,
    persistent_workers=False,
    dataset=dict(__dataset, sequences=['08']))
