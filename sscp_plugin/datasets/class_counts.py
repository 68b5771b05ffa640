"""Voxel class counts of a dataset split (for class weights of other data).

The published class weights derive from SemanticKITTI's train-split voxel
counts (:mod:`sscp_plugin.core.class_frequencies`). On other data the
frequencies differ -- a class that is common on SemanticKITTI (vegetation)
may be rare there and get too small a weight -- so
:func:`count_ssc_classes` counts a dataset's own targets, with exactly the
rules of training: :class:`~sscp_plugin.datasets.transforms.LoadSSCTarget`
(label map, ``.invalid`` voxels ignored). ``tools/class_frequencies.py``
wraps it for a config.
"""
from typing import Optional

import numpy as np
from mmengine.utils import ProgressBar

from ..core.label_map import IGNORE_INDEX

__all__ = ['count_ssc_classes']


def count_ssc_classes(dataset,
                      num_classes: int = 20,
                      progress: bool = True,
                      max_frames: Optional[int] = None) -> np.ndarray:
    """Count the SSC target classes of every frame of a dataset.

    Args:
        dataset: A dataset whose items are results dicts with ``gt_ssc``
            (uint8 ``[x, y, z]``, 255 = ignored), e.g. a
            :class:`~sscp_plugin.datasets.SemanticKittiSSCDataset` with the
            pipeline ``[LoadSSCTarget]``.
        num_classes: Number of classes including empty (20).
        progress: Show an mmengine progress bar.
        max_frames: Count only the first frames (None: all).

    Returns:
        int64 array ``[num_classes]``: voxels per class, ignored voxels
        left out.

    Raises:
        KeyError: an item has no ``gt_ssc`` (a frame without labels).
        ValueError: a target holds a class id >= ``num_classes`` (other than
            255), or the dataset is empty.
    """
    n = len(dataset) if max_frames is None else min(
        len(dataset), int(max_frames))
    if n == 0:
        raise ValueError('count_ssc_classes: the dataset has no frames')
    counts = np.zeros(num_classes, dtype=np.int64)
    bar = ProgressBar(n) if progress else None
    for i in range(n):
        item = dataset[i]
        if 'gt_ssc' not in item:
            name = item.get('voxel_label_path') or f'frame {i}'
            raise KeyError(f'{name}: no SSC target (gt_ssc); class counts '
                           'need labelled frames (train/val split)')
        target = np.asarray(item['gt_ssc']).ravel()
        hist = np.bincount(target, minlength=256)
        bad = np.flatnonzero(hist[num_classes:IGNORE_INDEX])
        if bad.size:
            raise ValueError(
                f'{item.get("voxel_label_path", f"frame {i}")}: target '
                f'class ids {(bad + num_classes).tolist()} >= num_classes='
                f'{num_classes}')
        counts += hist[:num_classes]
        if bar is not None:
            bar.update()
    if bar is not None:
        print()
    return counts
