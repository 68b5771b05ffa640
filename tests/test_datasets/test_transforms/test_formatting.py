"""Tests of PackSSCInputs (model inputs, data sample, memory)."""
import pickle

import numpy as np
import pytest
import torch
from mmengine.dataset import pseudo_collate

from sscp_plugin.core.grid import SEMANTIC_KITTI_GRID
from sscp_plugin.datasets.transforms import (BuildPriorTensor, PackSSCInputs,
                                             RaycastVisibility)
from sscp_plugin.structures import SSCDataSample

MIB = 1 << 20
DIMS = SEMANTIC_KITTI_GRID.dims


def full_frame(seed=0):
    rng = np.random.default_rng(seed)
    pts = np.hstack([
        rng.uniform([0, -25, -2], [50, 25, 4], (120000, 3)),
        rng.random((120000, 1))
    ]).astype(np.float32)
    res = dict(
        points=pts,
        pts_semantic_mask=rng.integers(0, 20, len(pts)),
        token='00/000000',
        sequence='00',
        frame_id='000000',
        sample_idx=0,
        z_offset=1,
        flip_y=True,
        flip_x=False,
        gt_ssc=rng.choice(np.array([0, 9, 255], np.uint8), DIMS))
    res = RaycastVisibility()(res)
    return BuildPriorTensor()(res)


def test_pack_types_and_metainfo():
    res = full_frame()
    out = PackSSCInputs()(dict(res))
    assert set(out) == {'inputs', 'data_samples'}
    assert set(out['inputs']) == {'prior'}
    prior = out['inputs']['prior']
    assert prior.dtype == torch.uint8 and tuple(prior.shape) == DIMS
    np.testing.assert_array_equal(prior.numpy(), res['prior'])
    sample = out['data_samples']
    assert isinstance(sample, SSCDataSample)
    assert sample.gt_ssc.dtype == torch.uint8
    np.testing.assert_array_equal(sample.gt_ssc.numpy(), res['gt_ssc'])
    assert sample.metainfo == dict(
        token='00/000000',
        sequence='00',
        frame_id='000000',
        sample_idx=0,
        num_states=21,
        flip_y=True,
        flip_x=False,
        z_offset=1)  # lidar_path is absent


def test_packed_sample_is_at_most_8_mib():
    out = PackSSCInputs()(full_frame())
    tensors = list(out['inputs'].values()) + [out['data_samples'].gt_ssc]
    nbytes = sum(t.numel() * t.element_size() for t in tensors)
    assert nbytes == 2 * 256 * 256 * 32  # two uint8 grids, 4 MiB
    assert nbytes <= 8 * MIB
    # what a data-loader worker sends to the main process
    assert len(pickle.dumps(out, protocol=pickle.HIGHEST_PROTOCOL)) <= 8 * MIB


def test_pack_optional_keys_and_collate():
    res = full_frame()
    t = PackSSCInputs(
        keys=('prior', 'points', 'pts_semantic_mask', 'visibility',
              'missing_key'))
    out = t(dict(res))
    assert set(out['inputs']) == {
        'prior', 'points', 'pts_semantic_mask', 'visibility'
    }
    assert out['inputs']['points'].dtype == torch.float32
    assert out['inputs']['points'].shape == (120000, 4)
    assert out['inputs']['pts_semantic_mask'].dtype == torch.int64
    assert out['inputs']['visibility'].dtype == torch.uint8
    batch = pseudo_collate([out, t(dict(res))])
    assert len(batch['data_samples']) == 2
    assert torch.equal(batch['inputs']['prior'][0],
                       batch['inputs']['prior'][1])
    no_gt = PackSSCInputs()(dict(prior=res['prior'], token='t'))
    assert 'gt_ssc' not in no_gt['data_samples']


def test_pack_rejects_float_onehot_prior():
    res = dict(prior=np.zeros((21, 4, 4, 2), np.float32))
    with pytest.raises(ValueError, match="encoding='index'"):
        PackSSCInputs()(res)
    with pytest.raises(ValueError, match="encoding='index'"):
        PackSSCInputs()(dict(prior=torch.zeros(4, 4, 2)))
    with pytest.raises(ValueError, match='gt_ssc'):
        PackSSCInputs()(
            dict(
                prior=np.zeros((4, 4, 2), np.uint8),
                gt_ssc=np.zeros((4, 4), np.uint8)))
