"""Priors cache store: keys, digests and atomic entry files.

The on-disk half of :class:`~sscp_plugin.datasets.transforms.CachedPriors`
(which decides what a key covers): :func:`spec_key` (SHA-1 of canonical
JSON, so equal settings give equal keys in any dict order),
:func:`diff_specs`, :func:`file_identity`, and :func:`write_cache_entry` /
:func:`read_cache_entry` for ``CACHE_ROOT/K/sequences/XX/NNNNNN-S.npz``
entries (``K``, ``S``: the settings and source keys, shortened) beside
``CACHE_ROOT/K/cache_meta.json``. Layout and failures: docs/priors_cache.md.
"""
import hashlib
import io
import json
import os
import os.path as osp
from typing import Any, List, Optional, Tuple

import numpy as np
from mmengine.fileio import get as fileio_get

from .io import SSCDataError, atomic_write_bytes

__all__ = [
    'PRIOR_CACHE_VERSION', 'CACHE_META_FILE', 'DIGEST_CHARS',
    'PriorCacheError', 'canonical_json', 'spec_key', 'diff_specs',
    'array_digest', 'file_identity', 'write_cache_entry', 'read_cache_entry'
]

#: Bumped whenever the entry format or the meaning of a key field changes.
#: 2: ``RaycastVisibility(mode='oracle')`` became the ICIP paper's oracle (the
#: old meaning is ``mode='denoised'``), so version-1 oracle entries are stale.
PRIOR_CACHE_VERSION = 2
#: Per settings-key directory: the settings spec as JSON.
CACHE_META_FILE = 'cache_meta.json'
#: Hex digits kept of the content digests stored in an entry.
DIGEST_CHARS = 16


class PriorCacheError(SSCDataError):
    """A priors cache entry is stale or corrupt (message names the file)."""


# --------------------------------------------------------------------------- #
# keys
def canonical_json(obj: Any) -> str:
    """Stable JSON text of ``obj`` (sorted keys, no spaces, tuples as lists).

    Args:
        obj: JSON-serialisable data (tuples become lists).

    Returns:
        str: the canonical text; equal data give equal text.

    Examples:
        >>> canonical_json({'b': (1, 2), 'a': 0.2})
        '{"a":0.2,"b":[1,2]}'
    """
    return json.dumps(
        obj, sort_keys=True, separators=(',', ':'), allow_nan=False)


def spec_key(spec: Any) -> str:
    """SHA-1 hex digest of :func:`canonical_json` of ``spec``.

    Examples:
        >>> spec_key({'a': 1, 'b': 2}) == spec_key({'b': 2, 'a': 1})
        True
        >>> len(spec_key({}))
        40
    """
    return hashlib.sha1(canonical_json(spec).encode()).hexdigest()


def _fmt(value: Any) -> str:
    return json.dumps(value) if not isinstance(value, str) else value


def diff_specs(old: Any, new: Any, prefix: str = '') -> List[str]:
    """The fields in which two specs differ, as ``'field: old -> new'``.

    Dicts are compared key by key, lists of equal length element by element
    (``transforms[1].delta``); anything else as a whole.

    Args:
        old: The stored spec.
        new: The current spec.
        prefix: Name of the spec's root field.

    Returns:
        list[str]: one line per differing leaf field; empty when equal.

    Examples:
        >>> diff_specs({'a': 1, 'l': [{'d': 0.2}]},
        ...            {'a': 1, 'l': [{'d': 0.3}]})
        ['l[0].d: 0.2 -> 0.3']
    """
    if isinstance(old, dict) and isinstance(new, dict):
        out = []
        for k in sorted(set(old) | set(new), key=str):
            name = f'{prefix}.{k}' if prefix else str(k)
            if k not in old:
                out.append(f'{name}: (absent) -> {_fmt(new[k])}')
            elif k not in new:
                out.append(f'{name}: {_fmt(old[k])} -> (absent)')
            else:
                out.extend(diff_specs(old[k], new[k], name))
        return out
    if (isinstance(old, (list, tuple)) and isinstance(new, (list, tuple))
            and len(old) == len(new)):
        out = []
        for i, (a, b) in enumerate(zip(old, new)):
            out.extend(diff_specs(a, b, f'{prefix}[{i}]'))
        return out
    if json.loads(canonical_json(old)) == json.loads(canonical_json(new)):
        return []
    return [f'{prefix or "value"}: {_fmt(old)} -> {_fmt(new)}']


# --------------------------------------------------------------------------- #
# digests
def array_digest(arr: np.ndarray) -> str:
    """SHA-1 of an array's dtype, shape and bytes (:data:`DIGEST_CHARS`
    hex digits)."""
    arr = np.ascontiguousarray(arr)
    h = hashlib.sha1(f'{arr.dtype.str}{arr.shape}'.encode())
    h.update(memoryview(arr).cast('B'))
    return h.hexdigest()[:DIGEST_CHARS]


def file_identity(path: Optional[str]) -> Tuple[Optional[str], dict]:
    """(real path, volatile identity) of a file.

    Local files are identified by size and ``mtime_ns`` (make-style),
    remote ``scheme://`` files by a digest of their content.

    Args:
        path: The file (None: no file).

    Returns:
        tuple: ``(path, identity)``; ``identity`` has ``exists`` plus
        ``size`` / ``mtime_ns`` or ``sha1``.
    """
    if path is None:
        return None, dict(exists=False)
    path = str(path)
    if '://' in path:  # remote backend: no cheap stat, hash the content
        try:
            data = fileio_get(path)
        except Exception:  # noqa: BLE001 - reported as "absent"
            return path, dict(exists=False)
        return path, dict(
            exists=True, sha1=hashlib.sha1(data).hexdigest()[:DIGEST_CHARS])
    real = osp.realpath(path)
    try:
        st = os.stat(real)
    except OSError:
        return real, dict(exists=False)
    return real, dict(
        exists=True, size=int(st.st_size), mtime_ns=int(st.st_mtime_ns))


# --------------------------------------------------------------------------- #
# entries
def write_cache_entry(path: str,
                      prior: np.ndarray,
                      meta: dict,
                      visibility: Optional[np.ndarray] = None) -> int:
    """Write one cache entry atomically (``np.savez_compressed``).

    The archive holds ``prior``, the optional ``visibility`` and ``meta``
    (the JSON text as uint8 bytes).

    Args:
        path: Final ``.npz`` path (parents are created).
        prior: uint8 ``[x, y, z]`` state-id grid.
        meta: JSON-serialisable meta data (the entry's keys).
        visibility: Optional uint8 visibility grid stored beside it.

    Returns:
        int: bytes written.

    Examples:
        >>> import tempfile, numpy as np
        >>> p = osp.join(tempfile.mkdtemp(), 'a', '000000-0.npz')
        >>> n = write_cache_entry(p, np.zeros((4, 4, 2), np.uint8), {})
        >>> read_cache_entry(p)['prior'].shape
        (4, 4, 2)
    """
    arrays = dict(
        prior=np.ascontiguousarray(prior, dtype=np.uint8),
        meta=np.frombuffer(canonical_json(meta).encode(), dtype=np.uint8))
    if visibility is not None:
        arrays['visibility'] = np.ascontiguousarray(visibility, dtype=np.uint8)
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    data = buf.getvalue()
    atomic_write_bytes(path, data)
    return len(data)


def read_cache_entry(path: str) -> dict:
    """Read a cache entry written by :func:`write_cache_entry`.

    Args:
        path: The ``.npz`` file.

    Returns:
        dict: ``prior`` (and ``visibility`` when stored) arrays and ``meta``.

    Raises:
        FileNotFoundError: no such file.
        PriorCacheError: the file is not a complete entry (truncated, not a
            zip, missing arrays, unreadable meta) — the message names it.
    """
    if not osp.isfile(path):
        raise FileNotFoundError(path)
    try:
        with np.load(path, allow_pickle=False) as npz:
            names = set(npz.files)
            missing = {'prior', 'meta'} - names
            if missing:
                raise PriorCacheError(
                    f'{path}: corrupt priors cache entry: no array(s) '
                    f'{sorted(missing)} (it holds {sorted(names)})')
            out = {k: npz[k] for k in ('prior', 'visibility') if k in names}
            meta_raw = npz['meta']
    except PriorCacheError:
        raise
    except Exception as e:  # noqa: BLE001 - zipfile/zlib/numpy errors
        raise PriorCacheError(
            f'{path}: corrupt priors cache entry, cannot be read '
            f'({type(e).__name__}: {e}); delete it or recompute') from e
    try:
        meta = json.loads(meta_raw.tobytes().decode())
        if not isinstance(meta, dict):
            raise ValueError('meta is not a JSON object')
    except (ValueError, UnicodeDecodeError) as e:
        raise PriorCacheError(f'{path}: corrupt priors cache entry: its meta '
                              f'data is not valid JSON ({e})') from e
    out['meta'] = meta
    return out
