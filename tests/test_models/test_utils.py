"""Shared model helpers (``sscp_plugin.models.utils``)."""
import pytest
import torch

from sscp_plugin.core.grid import SEMANTIC_KITTI_GRID
from sscp_plugin.models import one_hot_prior
from sscp_plugin.models.utils import (grid_of_batch, points_of_batch,
                                      prior_to_bev, reference_state)
from sscp_plugin.structures import SSCDataSample


def test_prior_bev_layout_is_height_major():
    # the one BEV coding of LMSCNet-SS and SSA-SC: one-hot, then folded
    prior = torch.full((1, 4, 4, 3), 2, dtype=torch.uint8)
    prior[0, 1, 2, 0] = 0
    prior[0, 3, 0, 2] = 4
    bev = prior_to_bev(one_hot_prior(prior, 5))
    assert bev.shape == (1, 15, 4, 4) and bev.dtype == torch.float32
    # channel z * S + s at (x, y)
    assert bev[0, 0 * 5 + 0, 1, 2] == 1 and bev[0, 0 * 5 + 2, 1, 2] == 0
    assert bev[0, 2 * 5 + 4, 3, 0] == 1
    assert bev[0, 1 * 5 + 2].sum() == 16  # height 1 is all state 2
    assert torch.all(bev.view(1, 3, 5, 4, 4).sum(2) == 1)
    with pytest.raises(ValueError, match=r'\[0, 4\] but num_states=4'):
        one_hot_prior(prior, 4)
    # binary occupancy = one state: channel = height
    occ = torch.zeros(1, 4, 4, 3, dtype=torch.bool)
    occ[0, 1, 2, 1] = True
    bev = prior_to_bev(occ[:, None].float())
    assert bev.shape == (1, 3, 4, 4)
    assert bev[0, 1, 1, 2] == 1 and bev.sum() == 1
    torch.testing.assert_close(bev, occ.float().permute(0, 3, 1, 2))


def test_reference_state_is_unknown():
    assert reference_state(2, 20) == 1
    assert reference_state(3, 20) == 2
    assert reference_state(21, 20) == 20


def test_grid_of_batch_and_points_of_batch():
    samples = [SSCDataSample(metainfo=dict(z_offset=1)), SSCDataSample()]
    assert grid_of_batch(SEMANTIC_KITTI_GRID, samples, 'M').z_offset == 1
    assert grid_of_batch(SEMANTIC_KITTI_GRID, None, 'M') is \
        SEMANTIC_KITTI_GRID
    mixed = [SSCDataSample(metainfo=dict(z_offset=z)) for z in (0, 1)]
    with pytest.raises(ValueError, match='different z_offset'):
        grid_of_batch(SEMANTIC_KITTI_GRID, mixed, 'M')
    pts = [torch.zeros(3, 4), torch.zeros(2, 4)]
    assert points_of_batch(dict(points=pts), 'points', 2, 'M', '') == pts
    with pytest.raises(KeyError, match="M: inputs have no 'points'; fix"):
        points_of_batch({}, 'points', 2, 'M', 'fix')
    with pytest.raises(ValueError, match="1 entries of 'points'"):
        points_of_batch(dict(points=pts[:1]), 'points', 2, 'M', '')
    with pytest.raises(KeyError, match='frame 1 of the batch'):
        points_of_batch(dict(points=[pts[0], None]), 'points', 2, 'M', '')
