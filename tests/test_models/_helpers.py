"""Small shared builders for the model tests (reduced grids)."""

import pytest
import torch
from mmengine.dataset import pseudo_collate

from sscp_plugin.structures import SSCDataSample
from tests._switches import slow_requested


def make_batch(dims, num_states, n=2, seed=0, with_gt=True, occ_frac=0.15):
    """A pseudo-collated batch like the pipeline's, with random content."""
    g = torch.Generator().manual_seed(seed)
    frames = []
    for i in range(n):
        prior = torch.randint(0, num_states, dims, generator=g)
        sample = SSCDataSample(
            metainfo=dict(
                num_states=num_states,
                token=f'08/{i:06d}',
                sequence='08',
                frame_id=f'{i:06d}'))
        if with_gt:
            occ = torch.rand(dims, generator=g) < occ_frac
            gt = torch.where(occ, torch.randint(1, 20, dims, generator=g), 0)
            gt[torch.rand(dims, generator=g) < 0.1] = 255
            sample.gt_ssc = gt.to(torch.uint8)
        frames.append(
            dict(
                inputs=dict(prior=prior.to(torch.uint8)), data_samples=sample))
    return pseudo_collate(frames)


def run_slow(request) -> None:
    """Skip unless asked for (``-m slow`` or ``SSCP_RUN_SLOW=1``)."""
    if not slow_requested(request.config):
        pytest.skip('slow (full resolution); run with -m slow')


def n_params(module) -> int:
    return sum(p.numel() for p in module.parameters())


def small_point_grid(dims, z_offset=0):
    """A reduced grid with SemanticKITTI's voxel size and x/z origin,
    centred in y (the point models' tests)."""
    from sscp_plugin.core.grid import VoxelGrid
    return VoxelGrid(
        min_bound=(0.0, -dims[1] * 0.1, -2.0),
        voxel_size=0.2,
        dims=dims,
        z_offset=z_offset)


def random_points(grid,
                  n: int,
                  seed: int,
                  margin: float = 0.0) -> torch.Tensor:
    """(n, 4) points [x, y, z, intensity] uniform in ``grid`` widened by
    ``margin`` metres on every side."""
    g = torch.Generator().manual_seed(seed)
    lo = torch.tensor(grid.min_bound) - margin
    ext = torch.tensor(grid.dims, dtype=torch.float32) * grid.voxel_size \
        + 2 * margin
    xyz = lo + torch.rand(n, 3, generator=g) * ext
    return torch.cat([xyz, torch.rand(n, 1, generator=g)], dim=1)


def make_point_frames(grid,
                      num_states,
                      n=2,
                      seed=0,
                      z_offset=None,
                      n_points=600,
                      margin=0.0):
    """Pipeline-like batch of the point models: PackSSCInputs outputs
    (prior, points, pseudo and GT point labels), pseudo-collated.

    ``z_offset``: None, one offset, or a list of one per frame."""
    import numpy as np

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
            points=random_points(grid, n_points, seed + i, margin).numpy(),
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
