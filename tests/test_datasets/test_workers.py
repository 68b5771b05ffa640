"""Data loading in forked worker processes through the real demo pipelines.

The visibility prior is computed by numba kernels (RaycastVisibility,
``parallel=True``). Forking after the main process started numba's GNU
OpenMP thread pool kills every child, so sscp_plugin.ops.raycast selects a
fork-safe threading layer at import. These tests run the parallel kernel in
the main process first (the dangerous order: validation or a first sample
in the main process, then a data loader forks its workers), then load the
same frames with ``num_workers=2`` (fork), built the way mmengine's Runner
builds a loader: the priors and targets must equal those of the main
process, and the random train transforms must be seeded per worker
(same seed -> same crops, other seed -> other crops).
"""
import os.path as osp

import numba
import pytest
import torch
from mmengine.config import Config
from mmengine.runner import Runner

from sscp_plugin.datasets.prior_stage import dataset_pipeline

REPO = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
DEMO_CFG = osp.join(REPO, 'configs', 'demo', 'lmscnet-ss_prior_demo.py')
N_FRAMES = 4


@pytest.fixture(scope='module')
def demo_cfg(tmp_path_factory):
    from sscp_plugin.demo import ensure_demo_data
    from sscp_plugin.utils import register_all_modules
    register_all_modules()
    root = ensure_demo_data(
        str(tmp_path_factory.mktemp('w') / 'demo'),
        sequences={
            '00': N_FRAMES,
            '08': 1
        },
        azimuth_steps=256,
        progress=False)
    cfg = Config.fromfile(DEMO_CFG)
    for split in ('train', 'val'):
        ds = cfg[f'{split}_dataloader'].dataset
        ds.update(
            data_root=root,
            pseudo_label_root=root,
            sequences=['00'],
            max_frames=N_FRAMES)
    # the val pipeline (no random transforms) on the train frames
    val = dataset_pipeline(cfg.val_dataloader.dataset)
    assert not any('Random' in t['type'] for t in val)
    assert any(t['type'] == 'RaycastVisibility' and t.get('parallel', True)
               for t in val)
    return cfg


def loader(dataset_cfg, num_workers, seed=0):
    """A loader built by mmengine's Runner.build_dataloader (its sampler,
    pseudo_collate and worker seeding), workers started with fork."""
    return Runner.build_dataloader(
        dict(
            dataset=dataset_cfg,
            batch_size=1,
            num_workers=num_workers,
            persistent_workers=False,
            timeout=300 if num_workers else 0,
            multiprocessing_context='fork' if num_workers else None,
            sampler=dict(type='DefaultSampler', shuffle=False)),
        seed=seed)


def frames(dataset_cfg, num_workers, seed=0):
    out = []
    for batch in loader(dataset_cfg, num_workers, seed):
        for prior, sample in zip(batch['inputs']['prior'],
                                 batch['data_samples']):
            draw = (sample.metainfo.get('crop_offset'),
                    sample.metainfo.get('flip_y'))
            out.append((sample.metainfo['token'], prior, sample.gt_ssc, draw))
    return out


def test_forked_workers_give_the_main_process_priors(demo_cfg):
    ds_cfg = demo_cfg.val_dataloader.dataset
    main = frames(ds_cfg, num_workers=0)  # starts numba's pool in this process
    assert numba.threading_layer() in ('tbb', 'omp', 'workqueue')
    forked = frames(ds_cfg, num_workers=2)
    assert [f[0] for f in main] == [f'00/{5 * i:06d}' for i in range(N_FRAMES)]
    assert [f[0] for f in forked] == [f[0] for f in main]
    for (tok, p0, g0, _), (_, p1, g1, _) in zip(main, forked):
        assert p0.dtype == torch.uint8 and p0.shape == (256, 256, 32), tok
        assert torch.equal(p0, p1), tok
        assert torch.equal(g0, g1), tok
    # the priors are not trivial: several states and visibility classes
    assert len(torch.unique(main[0][1])) > 5


def test_random_train_transforms_are_seeded_in_workers(demo_cfg):
    from sscp_plugin.datasets.transforms.formatting import DEFAULT_META_KEYS
    ds_cfg = demo_cfg.train_dataloader.dataset
    types = [t['type'] for t in dataset_pipeline(ds_cfg)]
    assert 'RandomCropSSC' in types and 'RandomFlipSSC' in types
    assert types[-1] == 'PackSSCInputs'  # record the draws in the metainfo
    ds_cfg.post_pipeline[-1]['meta_keys'] = tuple(DEFAULT_META_KEYS) + (
        'crop_offset', )
    a = frames(ds_cfg, num_workers=2, seed=0)
    b = frames(ds_cfg, num_workers=2, seed=0)
    c = frames(ds_cfg, num_workers=2, seed=1)
    assert [f[0] for f in a] == [f[0] for f in b] == [f[0] for f in c]
    for fa, fb in zip(a, b):
        assert fa[3] == fb[3] and torch.equal(fa[1], fb[1]), fa[0]
        assert torch.equal(fa[2], fb[2]), fa[0]
    assert all(f[3][0] is not None for f in a)
    assert [f[3] for f in a] != [f[3] for f in c]  # other crops / flips
    # frames 0 and 1 come from different workers: not one shared stream
    assert a[0][3] != a[1][3]
