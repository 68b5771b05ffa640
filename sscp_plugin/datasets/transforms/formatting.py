"""Pack a frame into model inputs and an :class:`SSCDataSample`."""
from typing import Sequence

import numpy as np
import torch
from mmcv.transforms import BaseTransform

from ...registry import TRANSFORMS
from ...structures import SSCDataSample

__all__ = ['PackSSCInputs']

DEFAULT_META_KEYS = ('token', 'sequence', 'frame_id', 'sample_idx',
                     'lidar_path', 'num_states', 'flip_y', 'flip_x',
                     'z_offset')

# dtype of each known input key; other keys keep their own dtype.
_INPUT_DTYPES = {
    'prior': torch.uint8,
    'visibility': torch.uint8,
    'voxel_occupancy': torch.bool,
    'points': torch.float32,
    'pts_semantic_mask': torch.int64,
    'pts_semantic_prob': torch.float32,
}


def _to_tensor(value, key: str) -> torch.Tensor:
    if isinstance(value, torch.Tensor):
        t = value
    else:
        arr = np.asarray(value)
        if arr.dtype == object:
            raise TypeError(f"PackSSCInputs: {key!r} is not an array "
                            f'(got {type(value).__name__})')
        t = torch.from_numpy(np.ascontiguousarray(arr))
    dtype = _INPUT_DTYPES.get(key)
    if dtype is not None and t.dtype != dtype:
        t = t.to(dtype)
    return t.contiguous()


@TRANSFORMS.register_module()
class PackSSCInputs(BaseTransform):
    """Build ``inputs`` (dict of tensors) and ``data_samples``.

    ``prior`` must be the uint8 index grid (``BuildPriorTensor(encoding=
    'index')``): the float one-hot expansion (21 × 8 MiB) belongs on the
    device, in the model's data preprocessor, so a packed sample stays small
    (prior 2 MiB + target 2 MiB).

    Required Keys:
        - the ``keys`` that are present (others are skipped)
        - gt_ssc (optional)
        - the ``meta_keys`` that are present

    Added Keys (the returned dict holds only these two):
        - inputs: dict of tensors — ``prior`` uint8 ``[X, Y, Z]``, ``points``
          float32 (N, 4), ``pts_semantic_mask`` int64 (N,),
          ``visibility`` uint8, ... for the keys present.
        - data_samples: :class:`SSCDataSample` with ``gt_ssc`` (uint8 tensor
          ``[X, Y, Z]``) when present and the metainfo of ``meta_keys``.

    Args:
        keys: Input keys to pack.
        meta_keys: Keys copied into the sample's metainfo when present.

    Raises:
        ValueError: for a float / one-hot ``prior`` or a ``gt_ssc`` that is
            not a 3-D grid.

    Examples:
        >>> import numpy as np
        >>> out = PackSSCInputs()(dict(prior=np.zeros((4, 4, 2), np.uint8),
        ...                            token='00/000000'))
        >>> out['inputs']['prior'].dtype, out['data_samples'].token
        (torch.uint8, '00/000000')
    """

    def __init__(self,
                 keys: Sequence[str] = ('prior', ),
                 meta_keys: Sequence[str] = DEFAULT_META_KEYS) -> None:
        self.keys = tuple(keys)
        self.meta_keys = tuple(meta_keys)

    def transform(self, results: dict) -> dict:
        """Return ``{'inputs': ..., 'data_samples': ...}``."""
        inputs = {}
        for key in self.keys:
            if results.get(key) is None:
                continue
            value = results[key]
            if key == 'prior':
                dt = getattr(value, 'dtype', None)
                is_float = (
                    value.is_floating_point() if isinstance(
                        value, torch.Tensor) else np.asarray(value).dtype.kind
                    == 'f')
                if is_float or value.ndim != 3:
                    raise ValueError(
                        f"PackSSCInputs: 'prior' is {dt} with shape "
                        f'{tuple(value.shape)}; pack the uint8 index grid '
                        "(BuildPriorTensor(encoding='index')) and expand it "
                        'to one-hot on the device')
                if not isinstance(value, torch.Tensor) and \
                        np.asarray(value).max(initial=0) > 255:
                    raise ValueError("PackSSCInputs: 'prior' state ids must "
                                     'fit in uint8')
            inputs[key] = _to_tensor(value, key)
        metainfo = {k: results[k] for k in self.meta_keys if k in results}
        sample = SSCDataSample(metainfo=metainfo)
        gt = results.get('gt_ssc')
        if gt is not None:
            if gt.ndim != 3:
                raise ValueError(f"PackSSCInputs: 'gt_ssc' must be a 3-D "
                                 '[x, y, z] grid, got shape '
                                 f'{tuple(gt.shape)}')
            sample.gt_ssc = _to_tensor(gt, 'gt_ssc').to(torch.uint8)
        return {'inputs': inputs, 'data_samples': sample}

    def __repr__(self) -> str:
        return (f'{type(self).__name__}(keys={self.keys}, '
                f'meta_keys={self.meta_keys})')
