"""Geometric augmentation that keeps points, priors and targets consistent."""
from typing import Optional, Sequence, Tuple

import numpy as np
import torch
from mmcv.transforms import BaseTransform

from ...core.grid import VoxelGrid
from ...registry import TRANSFORMS
from .priors import GridLike, resolve_grid

__all__ = ['RandomFlipSSC', 'RELEASE_FLIP_CHOICES']

_DEFAULT_KEYS = ('prior', 'visibility', 'gt_ssc', 'voxel_occupancy',
                 'free_space')

#: The SSC-Priors release's draw: x, y, both, then three times no flip.
RELEASE_FLIP_CHOICES = ((True, False), (False, True), (True, True),
                        (False, False), (False, False), (False, False))


def _flip_grid(arr, axis: int):
    if isinstance(arr, torch.Tensor):
        return torch.flip(arr, dims=(axis, )).contiguous()
    return np.ascontiguousarray(np.flip(arr, axis=axis))


def _mirror_coord(points, col: int, centre: float):
    """Mirror column ``col`` about ``centre`` (exact negation when 0)."""
    if isinstance(points, torch.Tensor):
        out = points.clone()
        if centre == 0.0:
            out[:, col] = -points[:, col]
        else:
            out[:, col] = (2.0 * centre - points[:, col].to(torch.float64)).to(
                points.dtype)
        return out
    out = np.array(points, copy=True)
    if centre == 0.0:
        out[:, col] = -out[:, col]
    else:
        out[:, col] = (2.0 * centre - out[:, col].astype(np.float64)).astype(
            out.dtype)
    return out


@TRANSFORMS.register_module()
class RandomFlipSSC(BaseTransform):
    """Random mirror of the scene along y (and optionally x).

    Every ``[x, y, z]`` grid listed in ``keys`` that is present is flipped
    on its spatial axes (the last three, so a one-hot ``(S, X, Y, Z)`` prior
    works too), and ``points`` are mirrored metrically about the grid's
    centre plane. Index ``j`` maps to ``ny - 1 - j``. For SemanticKITTI the
    grid spans y in [-25.6, 25.6), centre 0, so the mirror is exactly
    ``y → -y`` and the sensor (at y = 0) stays in place: a y-flipped scene is
    a physically valid scene and its visibility grid stays exactly the one
    ray casting would give (up to points lying exactly on a voxel face).
    The centre is computed from the grid bounds, not assumed.

    An x-flip maps ``i → nx - 1 - i`` and ``x → 51.2 - x``: it moves the
    sensor from the x = 0 face to the far x = 51.2 face while the flipped
    visibility still encodes rays from the old origin — the free-space cones
    then open towards the sensor instead of away from it, occlusion shadows
    point backwards and the point density falls off towards the sensor. The
    result is not a scene the lidar could produce, so ``flip_ratio_x``
    defaults to 0 (the JS3C-Net recipe also disables completion-grid flips).

    ``flip_choices`` replaces the two independent draws by one uniform draw
    of an ``(flip_x, flip_y)`` pair from a list: ``'release'`` is the
    SSC-Priors release's (x, y, both, none ×3: each axis 1/3, both 1/6),
    which flips x as well -- after the priors were built, like the release.

    ``pts_semantic_mask`` / ``pts_semantic_prob`` keep their order (points
    are mirrored in place). The applied flips are recorded; applying the
    transform twice records their parity (``flip_y`` is True iff the net
    result is flipped).

    Required Keys:
        - points (optional)
        - prior, visibility, gt_ssc, voxel_occupancy (each optional)
        - z_offset (optional)

    Modified Keys:
        - points and every grid in ``keys`` that is present

    Added Keys:
        - flip_y: bool
        - flip_x: bool

    Args:
        flip_ratio_y: Probability of the y mirror.
        flip_ratio_x: Probability of the x mirror (see above).
        keys: Grid keys to flip.
        flip_choices: None (independent draws with the two ratios), a list
            of ``(flip_x, flip_y)`` pairs drawn uniformly, or ``'release'``
            (:data:`RELEASE_FLIP_CHOICES`); the ratios are then unused.
        grid: Grid geometry (for the mirror planes); default SemanticKITTI's.
        z_offset: Unused for the mirror (z is never flipped); accepted for
            symmetry with the other transforms.

    Examples:
        >>> import numpy as np
        >>> t = RandomFlipSSC(flip_ratio_y=1.0)
        >>> out = t(dict(points=np.array([[1., 2., 3., 0.]], np.float32)))
        >>> out['points'][0, :3].tolist(), out['flip_y']
        ([1.0, -2.0, 3.0], True)
    """

    def __init__(self,
                 flip_ratio_y: float = 0.5,
                 flip_ratio_x: float = 0.0,
                 keys: Sequence[str] = _DEFAULT_KEYS,
                 flip_choices: Optional[Sequence] = None,
                 grid: GridLike = None,
                 z_offset: int = 0) -> None:
        for name, r in (('flip_ratio_y', flip_ratio_y), ('flip_ratio_x',
                                                         flip_ratio_x)):
            if not 0.0 <= float(r) <= 1.0:
                raise ValueError(f'{name} must lie in [0, 1], got {r}')
        self.flip_ratio_y = float(flip_ratio_y)
        self.flip_ratio_x = float(flip_ratio_x)
        self.keys = tuple(keys)
        self.flip_choices = self._check_choices(flip_choices)
        self.grid = grid
        self.z_offset = int(z_offset)
        resolve_grid({}, grid, z_offset)

    @staticmethod
    def _check_choices(
            choices: Optional[Sequence]) -> Optional[Tuple[Tuple[bool, bool]]]:
        if choices is None:
            return None
        if isinstance(choices, str):
            if choices != 'release':
                raise ValueError("flip_choices must be None, 'release' or a "
                                 f'list of (flip_x, flip_y), got {choices!r}')
            return RELEASE_FLIP_CHOICES
        pairs = []
        for c in choices:
            if (not isinstance(c, (list, tuple)) or len(c) != 2
                    or not all(isinstance(v, (bool, int)) for v in c)):
                raise ValueError('flip_choices entries must be (flip_x, '
                                 f'flip_y) pairs of bools, got {c!r}')
            pairs.append((bool(c[0]), bool(c[1])))
        if not pairs:
            raise ValueError('flip_choices must not be empty')
        return tuple(pairs)

    @staticmethod
    def centre(grid: VoxelGrid, axis: int) -> float:
        """Metric centre plane of ``grid`` along ``axis`` (0 = x, 1 = y)."""
        return grid.min_bound[axis] + grid.dims[axis] * grid.voxel_size / 2.0

    def _apply(self, results: dict, grid: VoxelGrid, axis: int) -> None:
        spatial_axis = axis - 3  # x -> -3, y -> -2
        for key in self.keys:
            arr = results.get(key)
            if arr is None:
                continue
            if arr.ndim < 3 or tuple(arr.shape[-3:]) != tuple(grid.dims):
                raise ValueError(
                    f'RandomFlipSSC: {key!r} of frame '
                    f'{results.get("token", "?")} has shape '
                    f'{tuple(arr.shape)}; its last three dims must be the '
                    f'grid {tuple(grid.dims)}')
            results[key] = _flip_grid(arr, spatial_axis)
        if results.get('points') is not None:
            results['points'] = _mirror_coord(results['points'], axis,
                                              self.centre(grid, axis))

    def transform(self, results: dict) -> dict:
        """Flip with the configured probabilities."""
        grid = resolve_grid(results, self.grid, self.z_offset)
        if self.flip_choices is None:
            do_y = bool(np.random.rand() < self.flip_ratio_y)
            do_x = bool(np.random.rand() < self.flip_ratio_x)
        else:
            do_x, do_y = self.flip_choices[np.random.randint(
                len(self.flip_choices))]
        if do_y:
            self._apply(results, grid, 1)
        if do_x:
            self._apply(results, grid, 0)
        results['flip_y'] = bool(results.get('flip_y', False)) ^ do_y
        results['flip_x'] = bool(results.get('flip_x', False)) ^ do_x
        return results

    def __repr__(self) -> str:
        return (f'{type(self).__name__}(flip_ratio_y={self.flip_ratio_y}, '
                f'flip_ratio_x={self.flip_ratio_x}, keys={self.keys}, '
                f'flip_choices={self.flip_choices})')
