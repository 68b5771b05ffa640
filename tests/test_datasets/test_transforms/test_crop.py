import numpy as np
import pytest
import torch

from sscp_plugin.datasets.transforms.crop import RandomCropSSC


def test_crop_is_consistent_across_keys():
    rng = np.random.default_rng(0)
    gt = rng.integers(0, 20, (16, 12, 4)).astype(np.uint8)
    prior = (gt + 1).astype(np.uint8)
    vis = torch.from_numpy(gt.copy())
    np.random.seed(3)
    out = RandomCropSSC(crop_size=(8, 6, 4))(
        dict(gt_ssc=gt, prior=prior, visibility=vis))
    i, j, k = out['crop_offset']
    assert out['gt_ssc'].shape == (8, 6, 4)
    np.testing.assert_array_equal(out['gt_ssc'], gt[i:i + 8, j:j + 6, k:k + 4])
    np.testing.assert_array_equal(out['prior'], out['gt_ssc'] + 1)
    assert isinstance(out['visibility'], torch.Tensor)
    np.testing.assert_array_equal(out['visibility'].numpy(), out['gt_ssc'])


def test_crop_offsets_cover_the_grid():
    gt = np.zeros((10, 10, 2), np.uint8)
    t = RandomCropSSC(crop_size=(5, 5, 2))
    np.random.seed(0)
    starts = {t(dict(gt_ssc=gt))['crop_offset'] for _ in range(300)}
    assert {s[0] for s in starts} == set(range(6))
    assert {s[2] for s in starts} == {0}


def test_crop_avoids_ignored_regions():
    gt = np.full((20, 4, 2), 255, np.uint8)
    gt[:5] = 0  # only the first 5 rows are observed
    t = RandomCropSSC(crop_size=(5, 4, 2), max_ignored_fraction=0.5)
    np.random.seed(1)
    good = sum(t(dict(gt_ssc=gt))['crop_offset'][0] <= 2 for _ in range(50))
    assert good >= 45  # uniform draws would give ~3/16 of 50


def test_crop_errors():
    with pytest.raises(ValueError, match='larger than the grid'):
        RandomCropSSC(crop_size=(9, 4, 2))(dict(gt_ssc=np.zeros((8, 4, 2))))
    with pytest.raises(ValueError, match='share it'):
        RandomCropSSC(crop_size=(2, 2, 2))(
            dict(gt_ssc=np.zeros((8, 4, 2)), prior=np.zeros((8, 4, 3))))
    with pytest.raises(KeyError, match='none of'):
        RandomCropSSC()(dict(token='08/000000'))
