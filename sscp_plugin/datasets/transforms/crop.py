"""Random crops of the voxel grids (CPU-sized training of dense backbones)."""
from typing import Sequence, Tuple

import numpy as np
from mmcv.transforms import BaseTransform

from ...registry import TRANSFORMS

__all__ = ['RandomCropSSC']

_DEFAULT_KEYS = ('prior', 'visibility', 'gt_ssc', 'voxel_occupancy')


@TRANSFORMS.register_module()
class RandomCropSSC(BaseTransform):
    """Cut the same random box out of every ``[x, y, z]`` grid.

    Fully convolutional backbones (LMSCNet-SS) can train on crops and still
    predict the full 256 x 256 x 32 grid at test time; this is how the demo
    configs fit a CPU budget. Priors must be computed on the full grid
    *before* the crop (rays start at the sensor, which a crop may exclude),
    so place this transform after ``BuildPriorTensor`` / ``RandomFlipSSC``.
    Point-based inputs (``points``) are left untouched and no longer align
    with the cropped grids; do not pack them after a crop.

    Required Keys:
        - every key of ``keys`` that is present (at least one)

    Modified Keys:
        - the present ``keys``, cropped on their last three axes

    Added Keys:
        - crop_offset: ``(i0, j0, k0)`` voxel index of the crop's corner

    Args:
        crop_size: ``(cx, cy, cz)`` in voxels; each must not exceed the grid.
        keys: Grid keys to crop together.
        max_ignored_fraction: Re-draw a crop (up to 50 times) whose
            ``gt_ssc`` is more than this fraction 255 (e.g. outside the
            observed area); 1.0 disables the check.

    Examples:
        >>> import numpy as np
        >>> t = RandomCropSSC(crop_size=(4, 4, 2))
        >>> out = t(dict(gt_ssc=np.zeros((8, 8, 2), np.uint8)))
        >>> out['gt_ssc'].shape
        (4, 4, 2)
    """

    MAX_DRAWS = 50

    def __init__(self,
                 crop_size: Sequence[int] = (128, 128, 32),
                 keys: Sequence[str] = _DEFAULT_KEYS,
                 max_ignored_fraction: float = 1.0) -> None:
        crop_size = tuple(int(c) for c in crop_size)
        if len(crop_size) != 3 or min(crop_size) <= 0:
            raise ValueError(f'crop_size must be 3 positive ints, got '
                             f'{crop_size}')
        if not 0.0 <= max_ignored_fraction <= 1.0:
            raise ValueError('max_ignored_fraction must lie in [0, 1]')
        self.crop_size = crop_size
        self.keys = tuple(keys)
        self.max_ignored_fraction = float(max_ignored_fraction)

    def _draw(self, dims: Tuple[int, int, int], gt) -> Tuple[int, int, int]:
        for _ in range(self.MAX_DRAWS):
            start = tuple(
                int(np.random.randint(0, d - c + 1))
                for d, c in zip(dims, self.crop_size))
            if gt is None or self.max_ignored_fraction >= 1.0:
                return start
            box = gt[tuple(
                slice(s, s + c) for s, c in zip(start, self.crop_size))]
            if (box == 255).mean() <= self.max_ignored_fraction:
                return start
        return start

    def transform(self, results: dict) -> dict:
        present = [k for k in self.keys if results.get(k) is not None]
        if not present:
            raise KeyError(f'RandomCropSSC: none of {self.keys} in the '
                           f'results of frame {results.get("token", "?")}')
        dims = tuple(results[present[0]].shape[-3:])
        for k in present:
            if tuple(results[k].shape[-3:]) != dims:
                raise ValueError(
                    f'RandomCropSSC: {k!r} has spatial shape '
                    f'{tuple(results[k].shape[-3:])}, {present[0]!r} has '
                    f'{dims}; all cropped grids must share it')
        if any(c > d for c, d in zip(self.crop_size, dims)):
            raise ValueError(f'RandomCropSSC: crop {self.crop_size} larger '
                             f'than the grid {dims}')
        start = self._draw(dims, results.get('gt_ssc'))
        window = (Ellipsis, ) + tuple(
            slice(s, s + c) for s, c in zip(start, self.crop_size))
        for k in present:
            arr = results[k][window]
            results[k] = (
                arr.contiguous()
                if hasattr(arr, 'contiguous') else np.ascontiguousarray(arr))
        results['crop_offset'] = start
        return results

    def __repr__(self) -> str:
        return (f'{type(self).__name__}(crop_size={self.crop_size}, '
                f'keys={self.keys})')
