"""A second, literal implementation of the SSC-Priors release's input grid.

The correctness oracle of :mod:`sscp_plugin.ops.release_priors` (written from
the release's description, independently of that module): torch float32
throughout, every free-space sample materialised (chunks of rays), points and
samples voxelized by one rule, a per-voxel histogram of 21 bins (0 = free,
1..19 classes, 20 = unlabelled), then the release's state rules. Values are
the release's (0 empty, 1..19, 255 unknown). Slow by design.
"""
from typing import Optional

import numpy as np
import torch

LO = torch.tensor([0.0, -25.6, -2.0])
HI = torch.tensor([51.2, 25.6, 4.4])
DIMS = (256, 256, 32)
STEP = 0.2


def _flat(xyz: torch.Tensor) -> torch.Tensor:
    inside = ((xyz >= LO) & (xyz <= HI)).all(dim=1)
    ijk = torch.floor((xyz[inside] - LO) / STEP).long()
    ijk = ijk[(ijk < torch.tensor(DIMS)).all(dim=1)]
    return (ijk[:, 0] * DIMS[1] + ijk[:, 1]) * DIMS[2] + ijk[:, 2]


def _samples(xyz: torch.Tensor, chunk: int = 4096) -> torch.Tensor:
    norm = xyz.norm(dim=1)
    dist = norm - STEP
    dirs = xyz / norm.unsqueeze(1)
    steps = int(torch.ceil(dist.max() / STEP).item())
    t = torch.arange(0, steps).unsqueeze(0) * STEP
    out = []
    for s in range(0, xyz.shape[0], chunk):
        d, u = dist[s:s + chunk], dirs[s:s + chunk]
        keep = t < d.unsqueeze(1)
        out.append((u.unsqueeze(1) * t.unsqueeze(2))[keep])
    return torch.cat(out) if out else torch.zeros(0, 3)


def reference_release_grid(points: np.ndarray, labels: Optional[np.ndarray],
                           dense: bool) -> np.ndarray:
    """The release's grid of one scan.

    Args:
        points: ``(N, >=3)`` float32.
        labels: ``(N,)`` train ids (0 unlabelled) or None (every point 1).
        dense: visibility ``'dense'`` (else ``'none'``).

    Returns:
        uint8 ``[256, 256, 32]`` with values 0 / 1..19 / 255.
    """
    xyz = torch.from_numpy(
        np.ascontiguousarray(points[:, :3], dtype=np.float32))
    lab = (
        torch.ones(xyz.shape[0], dtype=torch.long) if labels is None else
        torch.from_numpy(np.asarray(labels, dtype=np.int64)))
    lab = torch.where(lab == 0, torch.full_like(lab, 20), lab)
    hist = torch.zeros(DIMS[0] * DIMS[1] * DIMS[2], 21, dtype=torch.long)
    inside = ((xyz >= LO) & (xyz <= HI)).all(dim=1)
    ijk = torch.floor((xyz - LO) / STEP).long()
    keep = inside & (ijk < torch.tensor(DIMS)).all(dim=1)
    flat = _flat(xyz)
    hist.index_put_((flat, lab[keep]), torch.ones_like(flat), accumulate=True)
    if dense:
        free = _flat(_samples(xyz))
        hist[:, 0].index_put_((free, ), torch.ones_like(free), accumulate=True)
    has_class = hist[:, 1:20].sum(1) > 0
    majority = hist[:, 1:20].argmax(1) + 1
    if dense:
        grid = torch.full((hist.shape[0], ), 255, dtype=torch.long)
        grid[(hist[:, 0] > 0) & ~has_class] = 0
    else:
        grid = torch.zeros(hist.shape[0], dtype=torch.long)
        grid[(hist.sum(1) > 0) & ~has_class] = 255
    grid[has_class] = majority[has_class]
    return grid.to(torch.uint8).numpy().reshape(DIMS)
