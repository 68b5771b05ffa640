"""core.grid_guard: the out-of-grid check follows the voxelization rule."""
import numpy as np
import torch

from sscp_plugin.core.grid import VoxelGrid
from sscp_plugin.core.grid_guard import (grid_z_range, in_grid_counts,
                                         in_grid_counts_torch)


def test_numpy_and_torch_agree_with_points_to_voxels():
    grid = VoxelGrid(
        min_bound=(0.0, -1.6, -0.8), voxel_size=0.2, dims=(16, 16, 8))
    rng = np.random.default_rng(1)
    found_any = 0
    for trial in range(60):
        g = grid.with_z_offset((0, 1, -1)[trial % 3])
        n = int(rng.integers(0, 5))
        pts = rng.uniform(-1, 4, (n, 4)).astype(np.float32)
        if n > 0 and rng.random() < 0.3:
            pts[0, :3] = (np.nan, 0.0, 0.0)[trial % 2]  # non-finite / zero
        _, keep = g.points_to_voxels(pts)
        valid = (
            np.isfinite(pts[:, :3]).all(axis=1)
            & (np.abs(pts[:, :3]).sum(axis=1) > 0))
        found, n_valid = in_grid_counts(pts, g, (0, 0, 0))
        assert found == bool((keep & valid).any())
        if not found:
            assert n_valid == valid.sum()
        t_found, t_valid = in_grid_counts_torch(
            torch.from_numpy(pts), g, (0, 0, 0))
        assert (t_found, t_valid) == (found, int(valid.sum()))
        found_any += found
    assert 0 < found_any < 60  # both outcomes exercised


def test_grid_z_range_follows_z_offset():
    grid = VoxelGrid()
    assert grid_z_range(grid) == (-2.0, -2.0 + 32 * 0.2)
    lo, hi = grid_z_range(grid.with_z_offset(1))  # top layer drops out
    assert lo == -2.0 and abs(hi - 4.2) < 1e-9
    lo, hi = grid_z_range(grid.with_z_offset(-1))  # bottom layer drops out
    assert abs(lo + 1.8) < 1e-9 and abs(hi - 4.4) < 1e-9
