"""Point clouds of any lidar: KITTI ``.bin``, ``.npy`` / ``.npz``, ``.pcd``,
``.ply``, read as ``(N, 3)`` or ``(N, 4)`` float32 (x, y, z[, intensity]).

``.pcd`` / ``.ply`` go through open3d's tensor reader (custom attributes such
as ``intensity`` survive). Every failure is an :class:`SSCDataError` naming
the file. docs/inference.md lists the formats.
"""
import os.path as osp
from typing import Optional, Tuple

import numpy as np

from .io import SSCDataError
from .semantickitti import read_scan

__all__ = [
    'SCAN_EXTENSIONS', 'INTENSITY_ATTRIBUTES', 'read_point_cloud',
    'scan_extension'
]

#: File types :func:`read_point_cloud` reads.
SCAN_EXTENSIONS = ('.bin', '.npy', '.npz', '.pcd', '.ply')
#: Per-point attribute names taken as intensity in ``.pcd`` / ``.ply`` /
#: ``.npz`` files (first match wins).
INTENSITY_ATTRIBUTES = ('intensity', 'intensities', 'remission', 'reflectance',
                        'scalar_intensity', 'scalar_Intensity')


def scan_extension(path: str) -> str:
    """The lower-case extension of ``path`` if it is a scan type.

    Raises:
        SSCDataError: an extension :func:`read_point_cloud` cannot read.
    """
    ext = osp.splitext(str(path))[1].lower()
    if ext not in SCAN_EXTENSIONS:
        raise SSCDataError(
            f'{path}: unknown point-cloud extension {ext or "(none)"!r}; '
            f'supported: {", ".join(SCAN_EXTENSIONS)}')
    return ext


def _as_points(arr: np.ndarray, path: str) -> np.ndarray:
    if arr.ndim != 2 or arr.shape[1] < 3:
        raise SSCDataError(f'{path}: points must be an (N, 3) or (N, >= 4) '
                           f'array (x, y, z[, intensity]), got shape '
                           f'{arr.shape}')
    if arr.dtype.kind not in 'fiu':
        raise SSCDataError(f'{path}: points must be numbers, got dtype '
                           f'{arr.dtype}')
    return np.ascontiguousarray(arr[:, :4], dtype=np.float32)


def _read_numpy(path: str, ext: str) -> np.ndarray:
    try:
        if ext == '.npy':
            return np.load(path, allow_pickle=False)
        with np.load(path, allow_pickle=False) as npz:
            keys = list(npz.keys())
            for key in ('points', 'xyz', 'pc', 'point_cloud'):
                if key in keys:
                    arr = npz[key]
                    break
            else:
                if len(keys) != 1:
                    raise SSCDataError(
                        f'{path}: the .npz holds {keys}; name the (N, 3|4) '
                        "array 'points'")
                arr = npz[keys[0]]
            if arr.ndim == 2 and arr.shape[1] == 3:
                for key in INTENSITY_ATTRIBUTES:
                    if key in keys:
                        arr = np.concatenate([arr, npz[key].reshape(-1, 1)],
                                             axis=1)
                        break
            return arr
    except SSCDataError:
        raise
    except FileNotFoundError as e:
        raise SSCDataError(f'{path}: file not found') from e
    except Exception as e:  # noqa: BLE001 - numpy/zipfile/zlib errors
        raise SSCDataError(f'{path}: not a valid {ext} file '
                           f'({type(e).__name__}: {e})') from e


def _read_open3d(path: str) -> np.ndarray:
    try:
        import open3d as o3d
    except ImportError as e:  # pragma: no cover - open3d is a dependency
        raise SSCDataError(f'{path}: reading .pcd / .ply needs open3d '
                           '(pip install "sscp_plugin[vis]")') from e
    if not osp.isfile(path):
        raise SSCDataError(f'{path}: file not found')
    cloud = o3d.t.io.read_point_cloud(path)
    if 'positions' not in cloud.point:
        raise SSCDataError(
            f'{path}: open3d read no points (an empty or unreadable '
            f'{osp.splitext(path)[1]} file)')
    xyz = cloud.point.positions.numpy().reshape(-1, 3)
    for key in INTENSITY_ATTRIBUTES:
        if key in cloud.point:
            inten = cloud.point[key].numpy().reshape(-1)
            if inten.shape[0] != xyz.shape[0]:
                raise SSCDataError(f'{path}: {inten.shape[0]} {key} values '
                                   f'for {xyz.shape[0]} points')
            return np.concatenate([xyz, inten[:, None].astype(xyz.dtype)],
                                  axis=1)
    return xyz


def read_point_cloud(
        path: str,
        backend_args: Optional[dict] = None) -> Tuple[np.ndarray, bool]:
    """Read one scan file.

    Args:
        path: A ``.bin`` (KITTI float32 x, y, z, remission), ``.npy`` /
            ``.npz`` (an ``(N, 3|4+)`` array; in an ``.npz`` the array
            ``points`` or the only one, plus an ``intensity`` array if the
            points have 3 columns), ``.pcd`` or ``.ply`` file.
        backend_args: mmengine file backend arguments (``.bin`` only).

    Returns:
        ``(points, has_intensity)``: float32 ``(N, 4)`` with intensity in
        column 3, or ``(N, 3)`` when the file has none.

    Raises:
        SSCDataError: unknown extension, unreadable file, wrong shape or
            dtype -- naming the file.
    """
    path = str(path)
    ext = scan_extension(path)
    if ext == '.bin':
        if '://' not in path and not osp.isfile(path):
            raise SSCDataError(f'{path}: file not found')
        arr = read_scan(path, backend_args)
    elif ext in ('.npy', '.npz'):
        arr = _read_numpy(path, ext)
    else:
        arr = _read_open3d(path)
    points = _as_points(np.asarray(arr), path)
    return points, points.shape[1] == 4
