"""Helpers shared by the SSC model families.

* the BEV coding of the prior (:func:`prior_to_bev`, used by LMSCNet-SS and
  SSA-SC) and its reference state (:func:`reference_state`);
* per-batch views of the inputs of the point-based models (SSA-SC,
  JS3C-Net): the grid of a batch (:func:`grid_of_batch`), per-frame lists
  (:func:`points_of_batch`) and point voxelization on the device
  (:func:`points_to_voxel_coords`).
"""
from typing import List, Optional, Sequence, Tuple

import torch

from ..core.grid import SEMANTIC_KITTI_GRID, VoxelGrid  # noqa: F401 (doctests)
from ..core.prior_states import states_from_count

__all__ = [
    'OCCUPIED_STATE', 'prior_to_bev', 'reference_state', 'grid_of_batch',
    'points_of_batch', 'points_to_voxel_coords', 'CONV2D_KAIMING_INIT'
]

#: State 0 is "occupied / first class" in every encoding
#: (:mod:`sscp_plugin.core.prior_states`: BASELINE_OCCUPIED =
#: GEOMETRY_OCCUPIED = 0).
OCCUPIED_STATE = 0

#: The ``weights_init`` of the LMSCNet and SSA-SC originals, run before
#: training from scratch: every ``nn.Conv2d`` gets kaiming-uniform weights
#: (``nn.init.kaiming_uniform_`` defaults: a = 0, fan-in, leaky-ReLU gain
#: sqrt(2)) and zero biases. ``layer='Conv2d'`` matches ``nn.Conv2d`` only,
#: not ``ConvTranspose2d``, 3D or sparse convolutions, as in the originals.
CONV2D_KAIMING_INIT = dict(
    type='Kaiming',
    layer='Conv2d',
    a=0,
    mode='fan_in',
    nonlinearity='leaky_relu',
    distribution='uniform',
    bias=0)


def prior_to_bev(one_hot: torch.Tensor,
                 zero_state: Optional[int] = None) -> torch.Tensor:
    """Fold a one-hot prior ``[B, S, X, Y, Z]`` into BEV ``[B, Z·S, X, Y]``.

    Channel ``z · S + s`` of the result is state ``s`` of height bin ``z``:
    every height bin carries the full one-hot vector of its voxel. A binary
    occupancy ``[B, X, Y, Z]`` is the case ``S = 1``
    (``prior_to_bev(occ[:, None].float())``, channel = height).

    Args:
        one_hot: Float one-hot prior.
        zero_state: A state fed as zeros (the reference state of reference
            coding: UNKNOWN, docs/priors.md#how-the-backbones-take-the-prior);
            None keeps all.

    Returns:
        Contiguous BEV tensor.

    Examples:
        >>> oh = torch.zeros(1, 3, 2, 2, 4)
        >>> oh[0, 2, 1, 0, 3] = 1  # state 2 at x=1, y=0, z=3
        >>> bev = prior_to_bev(oh)
        >>> bev.shape, bool(bev[0, 3 * 3 + 2, 1, 0])
        (torch.Size([1, 12, 2, 2]), True)
        >>> bool(prior_to_bev(oh, zero_state=2).any())
        False
    """
    b, s, x, y, z = one_hot.shape
    if zero_state is not None:
        keep = torch.ones(s, device=one_hot.device, dtype=one_hot.dtype)
        keep[zero_state] = 0
        one_hot = one_hot * keep.view(1, s, 1, 1, 1)
    return one_hot.permute(0, 4, 1, 2, 3).reshape(b, z * s, x, y).contiguous()


def reference_state(num_states: int, num_classes: int) -> int:
    """The UNKNOWN state id of a ``num_states`` layout (``num_classes``
    includes "empty", i.e. 20 on SemanticKITTI).

    Examples:
        >>> reference_state(21, 20), reference_state(3, 20)
        (20, 2)
    """
    return states_from_count(num_states, num_classes - 1).unknown


def grid_of_batch(grid: VoxelGrid, data_samples: Optional[Sequence],
                  owner: str) -> VoxelGrid:
    """``grid`` with the ``z_offset`` the data samples carry (if any).

    Args:
        grid: The model's grid.
        data_samples: The batch's samples (their ``z_offset`` metainfo).
        owner: Model name for error messages.

    Returns:
        VoxelGrid: the grid of this batch.

    Raises:
        ValueError: if the samples of one batch disagree.

    Examples:
        >>> from sscp_plugin.structures import SSCDataSample
        >>> s = SSCDataSample(metainfo=dict(z_offset=1))
        >>> grid_of_batch(SEMANTIC_KITTI_GRID, [s], 'M').z_offset
        1
    """
    offsets = set()
    for s in data_samples or []:
        z = (getattr(s, 'metainfo', None) or {}).get('z_offset')
        if z is not None:
            offsets.add(int(z))
    if len(offsets) > 1:
        raise ValueError(f'{owner}: the frames of one batch have different '
                         f'z_offset values {sorted(offsets)} (mixed v1.0 / '
                         'v1.1 voxel data)')
    return grid.with_z_offset(offsets.pop()) if offsets else grid


def points_of_batch(inputs: dict, key: str, batch_size: int, owner: str,
                    hint: str) -> List[torch.Tensor]:
    """Per-frame tensors ``inputs[key]`` as a list of ``batch_size`` items.

    Args:
        inputs: Preprocessed inputs.
        key: Input key (``'points'``, ``'pts_semantic_mask'``, ...).
        batch_size: Number of frames.
        owner: Model name for error messages.
        hint: How to fix a missing key.

    Returns:
        list of tensors.

    Raises:
        KeyError: the key (or a frame's entry) is missing.
        ValueError: wrong number of frames.

    Examples:
        >>> pts = points_of_batch(dict(points=torch.zeros(5, 4)), 'points',
        ...                       1, 'M', 'pack points')
        >>> [tuple(p.shape) for p in pts]
        [(5, 4)]
    """
    value = inputs.get(key)
    if value is None:
        raise KeyError(f'{owner}: inputs have no {key!r}; {hint}')
    if isinstance(value, torch.Tensor):
        value = [value] if value.dim() in (1, 2) and batch_size == 1 \
            else list(value)
    value = list(value)
    if len(value) != batch_size:
        raise ValueError(f'{owner}: {len(value)} entries of {key!r} for a '
                         f'batch of {batch_size} frames')
    for i, v in enumerate(value):
        if v is None:
            raise KeyError(f'{owner}: frame {i} of the batch has no {key!r}; '
                           f'{hint}')
    return value


def points_to_voxel_coords(
        xyz: torch.Tensor,
        grid: VoxelGrid) -> Tuple[torch.Tensor, torch.Tensor]:
    """Voxel index of every point, as :meth:`VoxelGrid.points_to_voxels`.

    Computed in float64 so that it agrees with the numpy voxelization that
    produced the occupancy and the targets.

    Args:
        xyz: (N, 3) float tensor of metric coordinates (velodyne frame).
        grid: The voxel grid (its ``z_offset`` is added to the z index).

    Returns:
        tuple: ``(idx, keep)`` — (N, 3) int64 ``[i, j, k]`` indices and an
        (N,) bool mask of finite points inside the grid.

    Examples:
        >>> idx, keep = points_to_voxel_coords(torch.tensor([[0.1, 0.0, 0.0]]),
        ...                                    SEMANTIC_KITTI_GRID)
        >>> idx.tolist(), keep.tolist()
        ([[0, 128, 10]], [True])
    """
    rel = (xyz.double() - xyz.new_tensor(
        grid.min_bound, dtype=torch.float64)) / grid.voxel_size
    rel = torch.floor(rel)
    finite = torch.isfinite(rel).all(dim=1)
    rel = torch.where(finite[:, None], rel, torch.full_like(rel, -1.0))
    idx = rel.long()
    dims = torch.tensor(grid.dims, device=xyz.device)
    # metric extent first, then the layer shift (v1.0: layer 0 stays empty,
    # the top 0.2 m falls out), as VoxelGrid.points_to_voxels does
    keep = finite & (idx >= 0).all(dim=1) & (idx < dims).all(dim=1)
    idx[:, 2] += grid.z_offset
    keep &= (idx[:, 2] >= 0) & (idx[:, 2] < dims[2])
    return idx, keep
