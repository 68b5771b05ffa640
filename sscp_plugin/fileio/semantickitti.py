"""Readers and writers of the SemanticKITTI (SSC) file formats.

``read_*`` / ``write_*`` of scans, point labels, packed voxel masks, voxel
labels, poses and calibration. Every reader checks size and dtype and
raises :class:`~sscp_plugin.fileio.io.SSCDataError` naming the file; every
writer is atomic (:mod:`sscp_plugin.fileio.io`: temp file, ``os.replace``);
:func:`check_file_size` applies the size rules from ``os.stat``. Where the
files are is :mod:`sscp_plugin.fileio.layout`'s business. The formats:
docs/semantickitti.md#file-formats.
"""
import os
import os.path as osp
from typing import Optional, Sequence, Tuple

import numpy as np
from mmengine.fileio import get as fileio_get

from .io import SSCDataError, atomic_write_bytes

__all__ = [
    'read_scan', 'write_scan', 'read_point_labels', 'write_point_labels',
    'read_voxel_mask', 'write_voxel_mask', 'read_voxel_labels',
    'write_voxel_labels', 'pack_bits', 'unpack_bits', 'read_poses',
    'read_calib', 'check_file_size', 'scan_num_points'
]

DEFAULT_DIMS: Tuple[int, int, int] = (256, 256, 32)


def _read_bytes(path: str, backend_args: Optional[dict] = None) -> bytes:
    if '://' not in str(path) and not osp.isfile(path):
        raise SSCDataError(f'{path}: file not found')
    try:
        return fileio_get(path, backend_args=backend_args)
    except (OSError, ValueError) as e:
        raise SSCDataError(f'{path}: cannot read ({e})') from e


def _read_array(path: str,
                dtype,
                fmt: str,
                backend_args: Optional[dict] = None,
                **size_rule) -> np.ndarray:
    """A fresh, writable 1-D ``dtype`` array of the file's bytes, size
    checked by ``_check_size(path, size, fmt, **size_rule)``.

    Local files are read straight into the array: copying a 2 MB ``bytes``
    object into a new array costs ~2.5 ms of page faults here, ``readinto``
    ~0.1 ms.
    """
    if '://' in str(path) or backend_args is not None:
        data = _read_bytes(path, backend_args)
        _check_size(path, len(data), fmt, **size_rule)
        return np.frombuffer(data, dtype=dtype).copy()
    try:
        with open(path, 'rb') as f:
            size = os.fstat(f.fileno()).st_size
            _check_size(path, size, fmt, **size_rule)
            out = np.empty(size // np.dtype(dtype).itemsize, dtype=dtype)
            got = f.readinto(memoryview(out).cast('B')) if size else 0
    except FileNotFoundError:
        raise SSCDataError(f'{path}: file not found') from None
    except IsADirectoryError:
        raise SSCDataError(f'{path}: file not found (a directory)') from None
    except OSError as e:
        raise SSCDataError(f'{path}: cannot read ({e})') from e
    if got != size:
        raise SSCDataError(f'{path}: read {got} of {size} bytes (the file '
                           'changed while being read)')
    return out


# --------------------------------------------------------------------------- #
# size rules: one owner, used by the readers (on the bytes they read) and by
# check_file_size (on os.stat, for checkers that must not read every file)
FILE_FORMATS = ('scan', 'point_labels', 'voxel_mask', 'voxel_labels')


def _grid_voxels(path: str, dims: Sequence[int]) -> int:
    dims = tuple(int(d) for d in dims)
    if len(dims) != 3 or min(dims) < 1:
        raise ValueError(f'{path}: dims must be 3 positive sizes, got {dims}')
    return dims[0] * dims[1] * dims[2]


def _check_size(path: str,
                size: int,
                fmt: str,
                dims: Sequence[int] = DEFAULT_DIMS,
                num_points: Optional[int] = None) -> None:
    """Raise :class:`SSCDataError` if ``size`` bytes cannot be a ``fmt``
    file."""
    if fmt == 'scan':
        if size % 16:
            raise SSCDataError(
                f'{path}: scan size {size} bytes is not a multiple of 16 '
                '(4 float32 per point); the file is truncated or not a '
                'velodyne scan')
    elif fmt == 'point_labels':
        if size % 4:
            raise SSCDataError(f'{path}: label size {size} bytes is not a '
                               'multiple of 4 (one uint32 per point)')
        if num_points is not None and size // 4 != num_points:
            raise SSCDataError(f'{path}: {size // 4} labels for a scan of '
                               f'{num_points} points')
    elif fmt == 'voxel_mask':
        expected = _grid_voxels(path, dims) // 8
        if size != expected:
            raise SSCDataError(
                f'{path}: packed voxel file has {size} bytes, expected '
                f'{expected} for a {tuple(dims)} grid (1 bit per voxel)')
    elif fmt == 'voxel_labels':
        n = _grid_voxels(path, dims)
        if size != n * 2:
            raise SSCDataError(
                f'{path}: voxel label file has {size} bytes, expected '
                f'{n * 2} ({n} uint16 values for a {tuple(dims)} grid)')
    else:
        raise ValueError(f'unknown file format {fmt!r}; choose one of '
                         f'{list(FILE_FORMATS)}')


def check_file_size(path: str,
                    fmt: str,
                    dims: Sequence[int] = DEFAULT_DIMS,
                    num_points: Optional[int] = None) -> int:
    """Check a local file's size against its format without reading it.

    The same rules and messages as the readers (:func:`read_scan`,
    :func:`read_point_labels`, :func:`read_voxel_mask`,
    :func:`read_voxel_labels`), from ``os.stat`` only: for checkers that
    visit every file of a tree.

    Args:
        path: Local file.
        fmt: ``'scan'``, ``'point_labels'``, ``'voxel_mask'`` or
            ``'voxel_labels'``.
        dims: Grid shape of the voxel formats.
        num_points: Expected label count of ``'point_labels'``.

    Returns:
        int: The file size in bytes.

    Raises:
        SSCDataError: missing file or a size the format cannot have.

    Examples:
        >>> import os, tempfile
        >>> p = os.path.join(tempfile.mkdtemp(), 'x.bin')
        >>> atomic_write_bytes(p, bytes(32))
        >>> check_file_size(p, 'scan')
        32
    """
    if not osp.isfile(path):
        raise SSCDataError(f'{path}: file not found')
    size = osp.getsize(path)
    _check_size(path, size, fmt, dims, num_points)
    return size


def scan_num_points(path: str) -> int:
    """Point count of a local ``velodyne/*.bin`` scan, from its size.

    Raises:
        SSCDataError: missing file or a size not a multiple of 16 bytes.
    """
    return check_file_size(path, 'scan') // 16


# --------------------------------------------------------------------------- #
# scans and point labels
def read_scan(path: str, backend_args: Optional[dict] = None) -> np.ndarray:
    """Read a ``velodyne/*.bin`` scan.

    Returns:
        np.ndarray: (N, 4) float32 — x, y, z, remission.

    Raises:
        SSCDataError: missing file or size not a multiple of 16 bytes.
    """
    return _read_array(path, np.float32, 'scan', backend_args).reshape(-1, 4)


def write_scan(path: str, points: np.ndarray) -> None:
    """Write an (N, 4) float32 scan atomically.

    Examples:
        >>> import os, tempfile
        >>> path = os.path.join(tempfile.mkdtemp(), '000000.bin')
        >>> write_scan(path, np.zeros((3, 4), np.float32))
        >>> read_scan(path).shape
        (3, 4)
    """
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] != 4:
        raise SSCDataError(
            f'{path}: a scan must be (N, 4), got {points.shape}')
    atomic_write_bytes(path, points.astype(np.float32).tobytes())


def read_point_labels(path: str,
                      num_points: Optional[int] = None,
                      backend_args: Optional[dict] = None,
                      semantic_only: bool = True) -> np.ndarray:
    """Read a per-point ``.label`` file (uint32).

    Args:
        path: File path.
        num_points: Expected count (that of the scan); checked when given.
        semantic_only: Return the raw semantic id (lower 16 bits) as uint16
            instead of the full uint32 value.

    Raises:
        SSCDataError: missing file, size not a multiple of 4, or a count that
            differs from ``num_points``.
    """
    labels = _read_array(
        path, np.uint32, 'point_labels', backend_args, num_points=num_points)
    if semantic_only:
        return (labels & 0xFFFF).astype(np.uint16)
    return labels


def write_point_labels(path: str,
                       raw_labels: np.ndarray,
                       instance: Optional[np.ndarray] = None) -> None:
    """Write per-point raw ids (and optional instance ids) as uint32."""
    raw = np.asarray(raw_labels)
    if raw.ndim != 1:
        raise SSCDataError(f'{path}: labels must be 1-D, got {raw.shape}')
    if raw.size and (raw.min() < 0 or raw.max() >= 2**16):
        raise SSCDataError(f'{path}: raw ids must fit in 16 bits')
    out = raw.astype(np.uint32)
    if instance is not None:
        out |= (np.asarray(instance).astype(np.uint32) << 16)
    atomic_write_bytes(path, out.tobytes())


# --------------------------------------------------------------------------- #
# voxel files
def pack_bits(mask: np.ndarray) -> np.ndarray:
    """Pack a boolean ``[x, y, z]`` grid MSB-first into uint8 (the official
    format)."""
    return np.packbits(
        np.asarray(mask, dtype=bool).reshape(-1), bitorder='big')


def unpack_bits(packed: np.ndarray,
                dims: Sequence[int] = DEFAULT_DIMS) -> np.ndarray:
    """Inverse of :func:`pack_bits`."""
    n = int(np.prod(dims))
    return np.unpackbits(
        packed, bitorder='big', count=n).astype(bool).reshape(tuple(dims))


def read_voxel_mask(path: str,
                    dims: Sequence[int] = DEFAULT_DIMS,
                    backend_args: Optional[dict] = None) -> np.ndarray:
    """Read a packed voxel file (``.bin``, ``.invalid``, ``.occluded``).

    Returns:
        np.ndarray: bool array of shape ``dims`` in ``[x, y, z]`` order.
    """
    return unpack_bits(
        _read_array(path, np.uint8, 'voxel_mask', backend_args, dims=dims),
        dims)


def write_voxel_mask(path: str, mask: np.ndarray) -> None:
    """Write a boolean ``[x, y, z]`` grid in the packed official format."""
    mask = np.asarray(mask)
    if mask.size % 8:
        raise SSCDataError(f'{path}: voxel count {mask.size} is not a '
                           'multiple of 8')
    atomic_write_bytes(path, pack_bits(mask).tobytes())


def read_voxel_labels(path: str,
                      dims: Sequence[int] = DEFAULT_DIMS,
                      backend_args: Optional[dict] = None) -> np.ndarray:
    """Read a voxel ``.label`` file (uint16 raw id per voxel).

    Returns:
        np.ndarray: uint16 array of shape ``dims`` (``[x, y, z]``).
    """
    return _read_array(
        path, np.uint16, 'voxel_labels', backend_args,
        dims=dims).reshape(tuple(dims))


def write_voxel_labels(path: str, labels: np.ndarray) -> None:
    """Write a ``[x, y, z]`` grid of raw ids as uint16 (predictions, GT)."""
    labels = np.asarray(labels)
    if labels.size and (labels.min() < 0 or labels.max() >= 2**16):
        raise SSCDataError(f'{path}: voxel labels must fit in uint16')
    atomic_write_bytes(path, labels.astype(np.uint16).tobytes())


# --------------------------------------------------------------------------- #
# poses and calibration
def _text_lines(path: str, backend_args: Optional[dict] = None):
    data = _read_bytes(path, backend_args)
    try:
        text = data.decode('utf-8')
    except UnicodeDecodeError as e:
        raise SSCDataError(f'{path}: not a text file ({e})') from e
    return enumerate(text.splitlines(), 1)


def _numbers(path: str, lineno: int, key: str, text: str) -> np.ndarray:
    try:
        vals = np.array([float(v) for v in text.split()], dtype=np.float64)
    except ValueError as e:
        raise SSCDataError(f'{path}:{lineno}: {key}{e}') from e
    if not np.isfinite(vals).all():
        raise SSCDataError(f'{path}:{lineno}: {key}non-finite value (NaN or '
                           'inf) in a matrix')
    return vals


def read_poses(path: str, backend_args: Optional[dict] = None) -> np.ndarray:
    """Read ``poses.txt`` (12 floats per line) as (N, 4, 4) float64.

    Raises:
        SSCDataError: missing file, a line without exactly 12 numbers, or a
            non-finite value (file and line named).
    """
    rows = []
    for lineno, line in _text_lines(path, backend_args):
        if not line.strip():
            continue
        vals = _numbers(path, lineno, '', line)
        if vals.size != 12:
            raise SSCDataError(f'{path}:{lineno}: expected 12 numbers, '
                               f'got {vals.size}')
        rows.append(vals)
    poses = np.tile(np.eye(4), (len(rows), 1, 1))
    if rows:
        poses[:, :3, :] = np.asarray(rows).reshape(-1, 3, 4)
    return poses


def read_calib(path: str, backend_args: Optional[dict] = None) -> dict:
    """Read ``calib.txt`` into ``{name: (3, 4) or (4, 4) array}``.

    ``Tr`` (velodyne → camera 0) is returned as a 4x4 matrix.

    Raises:
        SSCDataError: missing file, a matrix without exactly 12 numbers, or
            a non-numeric / non-finite value (file and line named).
    """
    calib = {}
    for lineno, line in _text_lines(path, backend_args):
        if ':' not in line:
            continue
        key, vals = line.split(':', 1)
        key = key.strip()
        mat = _numbers(path, lineno, f'{key}: ', vals)
        if mat.size != 12:
            raise SSCDataError(f'{path}:{lineno}: {key} has {mat.size} '
                               'values, expected 12')
        mat = mat.reshape(3, 4)
        if key == 'Tr':
            mat = np.vstack([mat, [0, 0, 0, 1]])
        calib[key] = mat
    return calib
