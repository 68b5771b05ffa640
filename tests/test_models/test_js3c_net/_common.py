"""Shared builders of the JS3C-Net tests (reduced grids)."""
import numpy as np
import torch

from sscp_plugin.core.grid import VoxelGrid


def small_grid(dims=(32, 32, 16), z_offset=0) -> VoxelGrid:
    return VoxelGrid(
        min_bound=(0.0, -dims[1] * 0.1, -2.0),
        voxel_size=0.2,
        dims=dims,
        z_offset=z_offset)


def random_points(grid: VoxelGrid,
                  n: int,
                  seed: int,
                  margin: float = 0.0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    lo = torch.tensor(grid.min_bound) - margin
    ext = torch.tensor(grid.dims, dtype=torch.float32) * grid.voxel_size \
        + 2 * margin
    xyz = lo + torch.rand(n, 3, generator=g) * ext
    return torch.cat([xyz, torch.rand(n, 1, generator=g)], dim=1)


def make_frames(grid, num_states, n=2, seed=0, z_offset=None, n_points=500):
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
            points=random_points(grid, n_points, seed + i, 1.0).numpy(),
            pts_semantic_mask=g.integers(0, 20, n_points),
            gt_pts_semantic_mask=g.integers(0, 20, n_points),
            gt_ssc=gt,
            token=f'08/{i:06d}',
            num_states=num_states)
        if z_offset is not None:
            res['z_offset'] = z_offset
        frames.append(pack(res))
    return pseudo_collate(frames)


def decoder_input(net, *args):
    seen = {}
    decoder = net.backbone.decoder if hasattr(net, 'backbone') \
        else net.decoder
    h = decoder.register_forward_pre_hook(
        lambda m, a: seen.__setitem__('x', a[0].detach()))
    try:
        with torch.no_grad():
            out = net(*args)
    finally:
        h.remove()
    return seen['x'], out
