"""Shared builders of the SSA-SC tests (reduced grids)."""
import numpy as np
import torch

from sscp_plugin.core.grid import VoxelGrid
from sscp_plugin.models import one_hot_prior
from sscp_plugin.models.utils import prior_to_bev


def small_grid(dims=(32, 32, 32), z_offset=0) -> VoxelGrid:
    return VoxelGrid(
        min_bound=(0.0, -dims[1] * 0.1, -2.0),
        voxel_size=0.2,
        dims=dims,
        z_offset=z_offset)


def random_points(grid: VoxelGrid, n: int, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    lo = torch.tensor(grid.min_bound)
    ext = torch.tensor(grid.dims, dtype=torch.float32) * grid.voxel_size
    xyz = lo + torch.rand(n, 3, generator=g) * ext
    return torch.cat([xyz, torch.rand(n, 1, generator=g)], dim=1)


def bev_of(prior: torch.Tensor, num_states) -> torch.Tensor:
    """The backbone's BEV input of an index prior, as the wrapper builds it
    (``num_states=None``: binary occupancy of the non-zero states)."""
    if num_states is None:
        return prior_to_bev((prior != 0)[:, None].float())
    return prior_to_bev(one_hot_prior(prior, num_states))


def make_frames(grid, num_states, n=2, seed=0, z_offset=None, n_points=600):
    """Pipeline-like batch: PackSSCInputs outputs, pseudo-collated."""
    from mmengine.dataset import pseudo_collate

    from sscp_plugin.datasets.transforms.formatting import PackSSCInputs
    g = np.random.default_rng(seed)
    pack = PackSSCInputs(
        keys=('prior', 'points', 'pts_semantic_mask', 'gt_pts_semantic_mask'))
    frames = []
    for i in range(n):
        gt = np.where(
            g.random(grid.dims) < 0.15, g.integers(1, 20, grid.dims),
            0).astype(np.uint8)
        gt[g.random(grid.dims) < 0.1] = 255
        res = dict(
            prior=g.integers(0, num_states, grid.dims).astype(np.uint8),
            points=random_points(grid, n_points, seed + i).numpy(),
            pts_semantic_mask=g.integers(0, 20, n_points),
            gt_pts_semantic_mask=g.integers(0, 20, n_points),
            gt_ssc=gt,
            token=f'08/{i:06d}',
            num_states=num_states)
        if z_offset is not None:
            res['z_offset'] = z_offset[i] if isinstance(z_offset, list) \
                else z_offset
        frames.append(pack(res))
    return pseudo_collate(frames)
