"""Shared builders of the SSA-SC tests (reduced grids)."""
import torch

from sscp_plugin.models import one_hot_prior
from sscp_plugin.models.utils import prior_to_bev
from .._helpers import make_point_frames, random_points, small_point_grid

__all__ = ['small_grid', 'random_points', 'bev_of', 'make_frames']


def small_grid(dims=(32, 32, 32), z_offset=0):
    return small_point_grid(dims, z_offset)


def bev_of(prior: torch.Tensor, num_states) -> torch.Tensor:
    """The backbone's BEV input of an index prior, as the wrapper builds it
    (``num_states=None``: binary occupancy of the non-zero states)."""
    if num_states is None:
        return prior_to_bev((prior != 0)[:, None].float())
    return prior_to_bev(one_hot_prior(prior, num_states))


def make_frames(grid, num_states, n=2, seed=0, z_offset=None, n_points=600):
    """Pipeline-like batch (``z_offset`` per frame with a list)."""
    return make_point_frames(grid, num_states, n, seed, z_offset, n_points)
