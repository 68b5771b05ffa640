"""Keep the deterministic head of a pipeline in memory (one run's cache).

:class:`CacheInMemory` runs the transforms it wraps (reading the scan and
the target, ray casting, voting the prior) once per frame and answers later
calls from memory; the random transforms after it still draw every time, so
the training is the same, step for step. Unlike ``CachedPriors`` (on disk,
shared by runs) it lives in the process that runs the pipeline and trusts
the files not to change during the run; see
docs/priors_cache.md#in-memory-for-one-run-memory_cache-cacheinmemory.
"""
import copy
import logging
from typing import Dict, List, Optional, Sequence, Union

import numpy as np
from mmcv.transforms import BaseTransform
from mmengine.logging import print_log

from ...registry import TRANSFORMS, build_in_scope

__all__ = ['CacheInMemory']


def _nbytes(value) -> int:
    if isinstance(value, np.ndarray):
        return int(value.nbytes)
    if isinstance(value, dict):
        return sum(_nbytes(v) for v in value.values())
    if isinstance(value, (list, tuple)):
        return sum(_nbytes(v) for v in value)
    return 64  # scalars, strings, small objects


@TRANSFORMS.register_module()
class CacheInMemory(BaseTransform):
    """Run the wrapped deterministic transforms once per frame.

    The first call for a frame runs the wrapped transforms and keeps what
    they added or replaced in ``results``; later calls for the same frame
    return the input merged with a deep copy of it (so the transforms that
    follow may modify their arrays in place), without running them.

    Required Keys:
        - ``key`` (default ``lidar_path``): names the frame.
        - the wrapped transforms' Required Keys (on the first call).

    Added Keys:
        - what the wrapped transforms add.

    Modified Keys:
        - what the wrapped transforms modify.

    Args:
        transforms: The wrapped transforms (configs or instances). They must
            be deterministic: a transform whose type name starts with
            ``Random`` is refused.
        key: The results key that identifies a frame.
        max_bytes: Memory budget of the cache (numpy arrays counted by their
            size); once full, further frames are computed every time (logged
            once).

    Raises:
        ValueError: an empty or random transform list, a non-positive
            ``max_bytes``.
        KeyError: ``results`` without ``key`` (names the key and what the
            frame has).

    Examples:
        >>> t = CacheInMemory(transforms=[dict(type='LoadLidarScan')])
        >>> [type(x).__name__ for x in t.transforms]
        ['LoadLidarScan']
    """

    def __init__(self,
                 transforms: Sequence[Union[dict, BaseTransform]],
                 key: str = 'lidar_path',
                 max_bytes: int = 4 * 1024**3) -> None:
        built = [
            build_in_scope(TRANSFORMS, t) if isinstance(t, dict) else t
            for t in (transforms or [])
        ]
        if not built:
            raise ValueError('CacheInMemory: transforms is empty')
        random = [
            type(t).__name__ for t in built
            if type(t).__name__.startswith('Random')
        ]
        if random:
            raise ValueError(f'CacheInMemory: {random} draw random numbers; '
                             'keep them after the cached transforms (a '
                             'cached draw would repeat every epoch)')
        if not int(max_bytes) > 0:
            raise ValueError(f'CacheInMemory: max_bytes must be > 0, got '
                             f'{max_bytes!r}')
        self.transforms: List[BaseTransform] = built
        self.key = key
        self.max_bytes = int(max_bytes)
        self.nbytes = 0
        self.hits = 0
        self.misses = 0
        self._entries: Dict[object, dict] = {}
        self._full_logged = False

    def _run(self, results: dict) -> Optional[dict]:
        for t in self.transforms:
            results = t(results)
            if results is None:
                return None
        return results

    def transform(self, results: dict) -> Optional[dict]:
        """Merge the cached outputs of this frame into ``results``."""
        if self.key not in results:
            raise KeyError(f'CacheInMemory: the results have no {self.key!r} '
                           f'to name the frame by (keys: {sorted(results)}); '
                           'set key= to one they have')
        name = results[self.key]
        entry = self._entries.get(name)
        if entry is not None:
            self.hits += 1
            return {**results, **copy.deepcopy(entry)}
        self.misses += 1
        before = dict(results)
        out = self._run(results)
        if out is None:
            return None
        entry = {  # arrays may have been modified in place
            k: v
            for k, v in out.items() if k not in before or v is not before[k]
            or isinstance(v, np.ndarray)
        }
        size = _nbytes(entry)
        if self.nbytes + size <= self.max_bytes:
            # keep a private copy: the caller's transforms may write into it
            self._entries[name] = copy.deepcopy(entry)
            self.nbytes += size
        elif not self._full_logged:
            self._full_logged = True
            print_log(
                f'CacheInMemory: {len(self._entries)} frames fill max_bytes='
                f'{self.max_bytes:,}; further frames are computed every time',
                logger='current',
                level=logging.WARNING)
        return out

    def __repr__(self) -> str:
        names = ', '.join(type(t).__name__ for t in self.transforms)
        return (f'{type(self).__name__}(transforms=[{names}], '
                f'key={self.key!r}, max_bytes={self.max_bytes})')
