"""``CacheInMemory`` and the dataset's ``memory_cache`` option."""
import logging

import numpy as np
import pytest
import torch
from mmcv.transforms import BaseTransform
from mmengine.config import Config

from sscp_plugin.datasets import SemanticKittiSSCDataset
from sscp_plugin.datasets.transforms import CacheInMemory
from sscp_plugin.registry import TRANSFORMS, build_in_scope
from tests.helpers.tiny_demo import DEMO_CFG, make_demo


class Count(BaseTransform):
    """Adds ``arr`` (a fresh array per call) and counts its calls."""

    def __init__(self):
        self.calls = 0

    def transform(self, results):
        self.calls += 1
        results['arr'] = np.full(4, results['id'], dtype=np.int64)
        results['n_calls'] = self.calls
        return results


class Drop(BaseTransform):

    def transform(self, results):
        return None


class RandomThing(BaseTransform):

    def transform(self, results):
        return results


def test_runs_once_per_frame_and_returns_copies():
    count = Count()
    cache = CacheInMemory(transforms=[count], key='id')
    first = cache(dict(id=1))
    first['arr'][:] = -7  # a later transform writing in place
    again = cache(dict(id=1, other='x'))
    assert count.calls == 1 and (cache.hits, cache.misses) == (1, 1)
    assert again['arr'].tolist() == [1, 1, 1, 1]  # not the caller's -7
    assert again['n_calls'] == 1 and again['other'] == 'x'
    again['arr'][:] = -8
    assert cache(dict(id=1))['arr'].tolist() == [1, 1, 1, 1]
    assert cache(dict(id=2))['arr'].tolist() == [2, 2, 2, 2]
    assert count.calls == 2


def test_array_modified_in_place_is_cached():

    class Scale(BaseTransform):

        def transform(self, results):
            results['arr'] *= 10  # same object, new content
            return results

    cache = CacheInMemory(transforms=[Scale()], key='id')
    assert cache(dict(id=1, arr=np.ones(2)))['arr'].tolist() == [10, 10]
    assert cache(dict(id=1, arr=np.ones(2)))['arr'].tolist() == [10, 10]
    assert cache.hits == 1


def test_budget_full_computes_every_time(caplog):
    count = Count()
    cache = CacheInMemory(transforms=[count], key='id', max_bytes=40)
    with caplog.at_level(logging.WARNING):
        for _ in range(2):
            for i in range(3):
                assert cache(dict(id=i))['arr'][0] == i
    # one 4 x int64 array (32 B) + a scalar (64 B counted) does not fit 40 B
    assert count.calls == 6 and cache.nbytes == 0 and cache.hits == 0
    cache = CacheInMemory(transforms=[count], key='id', max_bytes=200)
    for _ in range(2):
        for i in range(3):
            cache(dict(id=i))
    assert cache.misses == 4 and cache.hits == 2  # frames 0, 1 kept


def test_dropped_frame_is_not_cached():
    cache = CacheInMemory(transforms=[Drop()], key='id')
    assert cache(dict(id=1)) is None and cache(dict(id=1)) is None
    assert cache.misses == 2


def test_refuses_bad_arguments():
    with pytest.raises(ValueError, match='empty'):
        CacheInMemory(transforms=[])
    with pytest.raises(ValueError, match='RandomThing'):
        CacheInMemory(transforms=[Count(), RandomThing()])
    with pytest.raises(ValueError, match='max_bytes'):
        CacheInMemory(transforms=[Count()], max_bytes=0)
    with pytest.raises(KeyError, match="'lidar_path'.*'id'"):
        CacheInMemory(transforms=[Count()])(dict(id=1))


def test_registered_and_builds_configs():
    # in the sscp scope whatever scope is current (a bare type resolves in
    # the current default scope: once, in CI, another test's 'mmengine')
    t = build_in_scope(
        TRANSFORMS,
        dict(
            type='CacheInMemory',
            transforms=[dict(type='LoadLidarScan')],
            max_bytes=10))
    assert isinstance(t, CacheInMemory) and t.max_bytes == 10
    assert type(t.transforms[0]).__name__ == 'LoadLidarScan'


# --------------------------------------------------------------------------- #
# the dataset option on the demo's training pipeline
@pytest.fixture(scope='module')
def demo(tmp_path_factory):
    root = make_demo(tmp_path_factory.mktemp('memcache') / 'demo')
    cfg = Config.fromfile(DEMO_CFG).train_dataloader.dataset.to_dict()
    cfg.pop('type')
    cfg.update(data_root=root, pseudo_label_root=root, max_frames=3)
    return cfg


def _samples(ds, epochs=3):
    out = []
    for epoch in range(epochs):
        for idx in range(len(ds)):
            np.random.seed(100 * epoch + idx)  # as EpochSeedHook would
            out.append(ds[idx])
    return out


def test_dataset_cache_gives_the_same_samples(demo):
    assert demo['memory_cache'] == dict()
    cached = SemanticKittiSSCDataset(**demo)
    plain = SemanticKittiSSCDataset(**{**demo, 'memory_cache': None})
    head = cached.pipeline.transforms[0]
    assert isinstance(head, CacheInMemory)
    assert [type(t).__name__ for t in head.transforms] == [
        'LoadLidarScan', 'LoadSSCTarget', 'LoadPseudoLabels',
        'RaycastVisibility', 'BuildPriorTensor'
    ]
    assert [type(t).__name__ for t in cached.pipeline.transforms[1:]
            ] == [type(t).__name__ for t in plain.pipeline.transforms[5:]]
    a, b = _samples(cached), _samples(plain)
    assert (head.misses, head.hits) == (3, 6)
    flips = set()
    for x, y in zip(a, b):
        sx, sy = x['data_samples'], y['data_samples']
        for k in ('token', 'flip_y'):
            assert sx.metainfo[k] == sy.metainfo[k], k
        assert torch.equal(x['inputs']['prior'], y['inputs']['prior'])
        assert torch.equal(sx.gt_ssc, sy.gt_ssc)
        flips.add(sx.metainfo['flip_y'])
    assert flips == {True, False}  # the random part still draws
    assert len({x['inputs']['prior'].sum().item() for x in a}) > 3  # crops


def test_dataset_cache_keeps_the_steps_before_post_pipeline(demo):
    """``memory_cache`` wraps ``pipeline`` and the prior stage, never the
    flip or ``post_pipeline``; ``until`` (a type name) is refused; a tool's
    empty pipeline has nothing to cache."""
    ds = SemanticKittiSSCDataset(**{**demo, 'prior': None})
    head = ds.pipeline.transforms[0]
    assert [type(t).__name__
            for t in head.transforms] == ['LoadLidarScan', 'LoadSSCTarget']
    assert [type(t).__name__ for t in ds.pipeline.transforms[1:]
            ] == ['RandomCropSSC', 'PackSSCInputs']
    with pytest.raises(ValueError, match='until'):
        SemanticKittiSSCDataset(
            **{
                **demo, 'memory_cache': dict(until='RandomFlipSSC')
            })
    ds = SemanticKittiSSCDataset(**{
        **demo, 'pipeline': [],
        'prior': None,
        'post_pipeline': []
    })
    assert ds.pipeline.transforms == []
