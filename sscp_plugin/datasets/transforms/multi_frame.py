"""Causal multi-frame visibility prior: free space seen from past scans.

:class:`RaycastVisibilityMultiFrame` is ``RaycastVisibility(mode='ours')``
on the current scan plus the free space that the past scans t-s, ...,
t-K·s (never a later one) saw from their own sensor positions, moved into
frame t through ``poses.txt`` / ``calib.txt``. Rules, the moving-object
policies and measured figures: docs/multi_frame.md.
"""
import os
import os.path as osp
from collections import OrderedDict
from typing import Dict, List, Optional, Tuple

import numba
import numpy as np
import torch

from ...core.label_map import SEMANTIC_KITTI
from ...fileio import (SSCDataError, layout, read_calib, read_point_labels,
                       read_poses, read_scan)
from ...fileio.prior_cache import file_identity
from ...ops.multi_frame_raycast import (_thread_pool, first_per_cell,
                                        mask_cols, merge_prepared, points_cols,
                                        prepare_past_scan,
                                        velo_past_to_current)
from ...ops.raycast import set_threads
from ...registry import TRANSFORMS
from ...utils.arrays import to_numpy
from .priors import GridLike, RaycastVisibility, _frame, resolve_grid

__all__ = ['RaycastVisibilityMultiFrame', 'MOVING_POLICIES', 'MOVABLE_TRAIN']

#: Moving-object policies (see the class docstring).
MOVING_POLICIES = ('labels', 'semantic', 'none')
#: Train ids of the movable classes: car, bicycle, motorcycle, truck,
#: other-vehicle, person, bicyclist, motorcyclist.
MOVABLE_TRAIN = tuple(range(1, 9))
#: Raw ids of SemanticKITTI's moving classes (moving-car ... moving-other-
#: vehicle) in ``labels/*.label``.
MOVING_RAW = tuple(range(252, 260))


def _data_root(results: dict) -> str:
    """The tree root: ``data_root`` if given, else from ``lidar_path``."""
    if results.get('data_root'):
        return str(results['data_root'])
    path = results.get('lidar_path')
    if not path:
        raise KeyError(f'RaycastVisibilityMultiFrame: frame '
                       f"{_frame(results)} has neither 'data_root' nor "
                       "'lidar_path' to find its past scans")
    root = osp.dirname(osp.dirname(osp.dirname(osp.dirname(str(path)))))
    seq, frame = results.get('sequence'), results.get('frame_id')
    if seq is None or frame is None:
        parts = osp.normpath(str(path)).split(osp.sep)
        seq, frame = parts[-3], osp.splitext(parts[-1])[0]
    if osp.normpath(layout.scan_path(root, seq,
                                     frame)) != osp.normpath(str(path)):
        raise SSCDataError(f'RaycastVisibilityMultiFrame: {path} is not '
                           'ROOT/sequences/XX/velodyne/NNNNNN.bin; give the '
                           "frame a 'data_root'")
    return root


@TRANSFORMS.register_module()
class RaycastVisibilityMultiFrame(RaycastVisibility):
    """Visibility prior with free space from past scans (causal).

    1. The current scan is ray cast exactly as ``RaycastVisibility(mode=
       'ours')`` (same ``delta``, ``safety_margin``); with ``num_past=0``
       the result is that grid, voxel for voxel.
    2. Past scans ``j = t - s, ..., t - K·s`` with ``j >= 0`` (fewer at a
       sequence start; ``results['num_past_scans']`` = the count used) are
       read from the frame's tree, moved into frame t by
       ``Tr^-1 · P_t^-1 · P_j · Tr`` and ray cast from their own sensor
       origin (one numba pass for all of them), each by the paper's rule
       with its *own* returns and safety volume. Their EMPTY voxels are
       added where the current grid is UNKNOWN, outside the current safety
       volume and outside the moving-object mask. Past returns never become
       OCCUPIED: things move, so a past return is no evidence of an
       occupied voxel at t (and a current return always wins).
    3. Moving objects (``moving``): a past ray must not carve space that
       something entered since.

       * ``'labels'`` (point labels at hand, the oracle track): past points
         with a moving raw id (252-259) cast no ray (an oncoming car's rays
         would cross where it stands at t), and past free space is
         suppressed in an object-scale box around the current movable
         points: per instance (upper 16 label bits) its voxel bounding box
         grown by ``moving_radius`` voxels in x/y (``moving_radius_z`` in
         z); points without an instance id get their own voxel grown.
       * ``'semantic'`` (deployable: the segmentor's labels of frame t,
         ``pts_semantic_mask``): the voxels of current points with a
         movable train id (1..8) grown by ``moving_radius`` /
         ``moving_radius_z`` voxels. Past moving points cannot be told
         apart (no past labels), so only the current neighbourhood is
         protected.
       * ``'none'``: nothing is suppressed.

    Required Keys:
        - points, z_offset (optional), sequence + frame_id (or token)
        - lidar_path (or data_root), poses_path / calib_path (or the tree's)
        - pts_semantic_mask (``moving='semantic'``)
        - pts_semantic_mask_path (``moving='labels'``; else the tree's)

    Added Keys:
        - visibility: uint8 ``[x, y, z]``; 0 unknown, 1 empty, 2 occupied.
        - num_past_scans: int, past scans used.
        - past_frame_ids: list of the past frame ids used (newest first).

    Args:
        num_past: K, past scans wanted.
        stride: s, frames between two used scans.
        delta: Marker spacing in metres.
        safety_margin: Safety-cube edge in voxels (current and past scans).
        moving: ``'labels'``, ``'semantic'`` or ``'none'``.
        moving_radius: Growth in x/y (voxels) of the moving-object mask.
        moving_radius_z: Growth in z (voxels).
        max_past_points: If set, each past scan keeps at most this many
            points, evenly strided (scans are stored ring by ring, so the
            angular coverage stays uniform); bounds the cost.
        past_ray_cell: Each past scan casts one ray per cube of this edge
            (metres) in its own sensor frame: that of its first return
            there in scan order (``first_per_cell``); all its returns
            still stop its markers and make its safety volume. Rays to one
            0.2 m cube mark nearly the same voxels: at 0.2 m a K=4 scan
            casts ~4.5x fewer rays and keeps 99 % of the past free space
            (docs/multi_frame.md). ``None``: every return casts its ray.
        missing_past: ``'raise'`` or ``'skip'`` for a past scan file that
            is absent although ``j >= 0``.
        past_cache: Past scans (read, filtered, float32 in their own
            frame, with their ray indices) kept in an LRU cache keyed by
            the path, size and ``mtime_ns`` of the scan (and label) file:
            consecutive frames share ``num_past - 1`` of them. ``None`` =
            ``num_past + 1``; 0 disables it. Results never depend on it.
        z_offset, grid, parallel, num_threads, out_of_grid: as
            :class:`RaycastVisibility`.

    Examples:
        >>> t = RaycastVisibilityMultiFrame(num_past=0)
        >>> out = t(dict(points=np.array([[1.0, 0.05, 0.05, 0.]], np.float32)))
        >>> out['num_past_scans'], int(out['visibility'][5, 128, 10])
        (0, 2)
    """

    def __init__(self,
                 num_past: int = 4,
                 stride: int = 1,
                 delta: float = 0.2,
                 safety_margin: int = 5,
                 moving: str = 'semantic',
                 moving_radius: int = 5,
                 moving_radius_z: int = 2,
                 max_past_points: Optional[int] = None,
                 past_ray_cell: Optional[float] = 0.2,
                 missing_past: str = 'raise',
                 past_cache: Optional[int] = None,
                 z_offset: int = 0,
                 grid: GridLike = None,
                 parallel: bool = True,
                 num_threads: Optional[int] = None,
                 out_of_grid: str = 'raise') -> None:
        super().__init__(
            delta=delta,
            safety_margin=safety_margin,
            mode='ours',
            z_offset=z_offset,
            grid=grid,
            backend='numba',
            parallel=parallel,
            num_threads=num_threads,
            out_of_grid=out_of_grid)
        if int(num_past) != num_past or num_past < 0:
            raise ValueError(f'num_past must be an int >= 0, got {num_past!r}')
        if int(stride) != stride or stride < 1:
            raise ValueError(f'stride must be an int >= 1, got {stride!r}')
        if moving not in MOVING_POLICIES:
            raise ValueError(f'moving must be one of {MOVING_POLICIES}, got '
                             f'{moving!r}')
        for name, v in (('moving_radius', moving_radius), ('moving_radius_z',
                                                           moving_radius_z)):
            if int(v) != v or v < 0:
                raise ValueError(f'{name} must be an int >= 0, got {v!r}')
        if max_past_points is not None and int(max_past_points) < 1:
            raise ValueError(f'max_past_points must be >= 1 or None, got '
                             f'{max_past_points!r}')
        if missing_past not in ('raise', 'skip'):
            raise ValueError(f"missing_past must be 'raise' or 'skip', got "
                             f'{missing_past!r}')
        self.num_past = int(num_past)
        self.stride = int(stride)
        self.moving = moving
        self.moving_radius = int(moving_radius)
        self.moving_radius_z = int(moving_radius_z)
        self.max_past_points = (None if max_past_points is None else
                                int(max_past_points))
        if past_ray_cell is not None and not float(past_ray_cell) > 0:
            raise ValueError(f'past_ray_cell must be > 0 or None, got '
                             f'{past_ray_cell!r}')
        self.past_ray_cell = (None if past_ray_cell is None else
                              float(past_ray_cell))
        self.missing_past = missing_past
        if past_cache is not None and (int(past_cache) != past_cache
                                       or past_cache < 0):
            raise ValueError(f'past_cache must be an int >= 0 or None, got '
                             f'{past_cache!r}')
        self.past_cache = (
            self.num_past + 1 if past_cache is None else int(past_cache))
        self._scan_cache: 'OrderedDict[tuple, tuple]' = OrderedDict()
        self._seq_cache: Dict[Tuple[str, str], Tuple[np.ndarray,
                                                     np.ndarray]] = {}

    # ------------------------------------------------------------------ #
    def _ids(self, results: dict) -> Tuple[str, int]:
        seq, frame = results.get('sequence'), results.get('frame_id')
        if seq is None or frame is None:
            token = results.get('token')
            if token is None or '/' not in str(token):
                raise KeyError('RaycastVisibilityMultiFrame: the results '
                               "have no 'sequence'/'frame_id' (or token "
                               "'XX/NNNNNN')")
            seq, frame = str(token).rsplit('/', 1)
        return layout.sequence_id(seq), int(layout.frame_id(frame))

    def past_frames(self, results: dict) -> List[str]:
        """Frame ids of the past scans this frame uses (newest first).

        Only ``j = t - k·stride >= 0``; with ``missing_past='skip'`` absent
        scan files are left out. Reads nothing but directory entries.
        """
        if self.num_past == 0:
            return []
        seq, t = self._ids(results)
        root = _data_root(results)
        out = []
        for k in range(1, self.num_past + 1):
            j = t - k * self.stride
            if j < 0:
                break
            fid = layout.frame_id(j)
            if (self.missing_past == 'skip'
                    and not osp.isfile(layout.scan_path(root, seq, fid))):
                continue
            out.append(fid)
        return out

    def _poses(self, results: dict, root: str,
               seq: str) -> Tuple[np.ndarray, np.ndarray]:
        poses_path = results.get('poses_path') or layout.poses_path(root, seq)
        calib_path = results.get('calib_path') or layout.calib_path(root, seq)
        key = (str(poses_path), str(calib_path))
        hit = self._seq_cache.get(key)
        if hit is None:
            poses = read_poses(poses_path)
            calib = read_calib(calib_path)
            if 'Tr' not in calib:
                raise SSCDataError(f'{calib_path}: no Tr (velodyne -> '
                                   'camera) matrix')
            hit = (poses, calib['Tr'])
            self._seq_cache[key] = hit
        return hit

    def _start_past(self, results: dict, frames: List[str], grid):
        """Read (through the LRU cache) and prepare the past scans
        (:func:`prepare_past_scan`); on threads, so that it runs while the
        current scan is cast. Returns a callable giving the prepared scans
        (re-raising a worker's error)."""
        seq, t = self._ids(results)
        root = _data_root(results)
        poses, tr = self._poses(results, root, seq)
        if t >= len(poses):
            raise SSCDataError(f'{layout.poses_path(root, seq)}: no pose for '
                               f'frame {t} ({len(poses)} poses)')
        files = [self._past_files(root, seq, f) for f in frames]
        keys = [
            self._identity(fs) if self.past_cache else None for fs in files
        ]
        spec = (self.max_past_points, self.moving == 'labels',
                self.past_ray_cell)
        hits = []
        for key in keys:
            hit = None if key is None else self._scan_cache.get(key + spec)
            if hit is not None:
                self._scan_cache.move_to_end(key + spec)
            hits.append(hit)
        moves = [
            velo_past_to_current(poses[t], poses[int(f)], tr) for f in frames
        ]

        n_threads = numba.get_num_threads() if self.parallel else 1

        def job(i):  # each scan serial: the threads run scans side by side
            entry = hits[i] or self._load_past(*files[i])
            scan, ray_idx = entry
            T = moves[i]
            return entry, prepare_past_scan(scan, T[:3, 3], grid,
                                            self.safety_margin, ray_idx, T,
                                            self.delta)

        # past scans need nothing of the current one: read, moved and marked
        # on threads (each serial) while the main thread casts the current
        # scan, whose serial steps leave cores idle
        if n_threads > 1:
            pool = _thread_pool(min(len(frames), n_threads))
            futures = [pool.submit(job, i) for i in range(len(frames))]

            def collect():
                return [f.result() for f in futures]
        else:

            def collect():
                return [job(i) for i in range(len(frames))]

        def finish():
            done = collect()
            for i, (entry, _) in enumerate(done):
                # cache only what was read under an unchanged identity
                key = keys[i]
                if (hits[i] is None and key is not None
                        and self._identity(files[i]) == key):
                    for arr in entry:
                        if arr is not None:
                            arr.setflags(write=False)
                    self._scan_cache[key + spec] = entry
                    while len(self._scan_cache) > self.past_cache:
                        self._scan_cache.popitem(last=False)
            return [prepared for _, prepared in done]

        return finish

    def clear_cache(self) -> None:
        """Forget the cached past scans (the poses stay)."""
        self._scan_cache.clear()

    def _past_files(self, root: str, seq: str,
                    fid: str) -> Tuple[str, Optional[str]]:
        path = layout.scan_path(root, seq, fid)
        lpath = (
            layout.point_label_path(root, seq, fid)
            if self.moving == 'labels' else None)
        return path, lpath

    @staticmethod
    def _identity(files) -> Optional[tuple]:
        """Path, size and ``mtime_ns`` of each file; None: not cacheable."""
        out = []
        for f in files:
            if f is None:
                continue
            if '://' in f:
                return None  # remote: no cheap identity, no caching
            try:
                st = os.stat(f)
            except OSError:
                return None
            out.append((osp.realpath(f), st.st_size, st.st_mtime_ns))
        return tuple(out)

    def _load_past(
            self, path: str,
            lpath: Optional[str]) -> Tuple[np.ndarray, Optional[np.ndarray]]:
        """Past scan (float32, own frame) filtered by ``moving='labels'``
        and ``max_past_points``, and its ray-casting returns' indices
        (``past_ray_cell``; None: all). Thread-safe: no state touched."""
        scan = read_scan(path)
        if lpath is not None:
            raw = read_point_labels(lpath, num_points=len(scan))
            scan = scan[~np.isin(raw, MOVING_RAW)]
        if (self.max_past_points is not None
                and len(scan) > self.max_past_points):
            keep = np.linspace(0,
                               len(scan) - 1,
                               self.max_past_points).astype(np.int64)
            scan = scan[keep]
        ray_idx = (None if self.past_ray_cell is None else first_per_cell(
            scan, self.past_ray_cell))
        return scan, ray_idx

    def _suppress(self, results: dict, points: np.ndarray,
                  grid) -> Optional[np.ndarray]:
        if self.moving == 'none':
            return None
        hxy, hz = self.moving_radius, self.moving_radius_z
        if self.moving == 'semantic':
            if results.get('pts_semantic_mask') is None:
                raise KeyError(
                    "RaycastVisibilityMultiFrame(moving='semantic'): frame "
                    f"{_frame(results)} has no 'pts_semantic_mask' (add "
                    'LoadPseudoLabels before it)')
            sem = to_numpy(results['pts_semantic_mask']).reshape(-1)
            if len(sem) != len(points):
                raise ValueError(f'RaycastVisibilityMultiFrame: frame '
                                 f'{_frame(results)}: {len(sem)} labels for '
                                 f'{len(points)} points')
            sel = np.isin(sem, MOVABLE_TRAIN)
            return points_cols(points[sel], grid, hxy, hz)
        # labels: the frame's own label file, instance bits included
        seq, t = self._ids(results)
        lpath = results.get('pts_semantic_mask_path') or \
            layout.point_label_path(_data_root(results), seq, t)
        full = read_point_labels(
            lpath, num_points=len(points), semantic_only=False)
        label_map = results.get('label_map', SEMANTIC_KITTI)
        train = label_map.raw_to_train_lut[(full & 0xFFFF).astype(np.int64)]
        sel = np.isin(train, MOVABLE_TRAIN)
        idx, keep = grid.points_to_voxels(points[sel])
        inst = (full[sel] >> 16)[keep]
        sem = train[sel][keep]
        idx = idx[keep]
        mask = np.zeros(grid.dims, dtype=bool)
        mask[idx[:, 0], idx[:, 1], idx[:, 2]] = True
        if len(idx):
            key = sem.astype(np.int64) * (1 << 16) + inst
            for k in np.unique(key[inst > 0]):
                b = idx[key == k]
                lo, hi = b.min(axis=0), b.max(axis=0) + 1
                mask[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]] = True
        return mask_cols(mask, hxy, hz)

    # ------------------------------------------------------------------ #
    def transform(self, results: dict) -> dict:
        """Add ``visibility``, ``num_past_scans`` and ``past_frame_ids``."""
        frames = self.past_frames(results)
        past = None
        if frames:  # past scans are read and prepared during the current cast
            grid = resolve_grid(results, self.grid, self.z_offset)
            set_threads(self.num_threads)
            try:
                past = self._start_past(results, frames, grid)
            except SSCDataError:
                raise
            except ValueError as e:
                raise ValueError(f'RaycastVisibilityMultiFrame: frame '
                                 f'{_frame(results)}: {e}') from e
        results = super().transform(results)
        results['num_past_scans'] = len(frames)
        results['past_frame_ids'] = frames
        if past is None:
            return results
        vis = results['visibility']
        is_tensor = isinstance(vis, torch.Tensor)
        points = np.ascontiguousarray(to_numpy(results['points']))
        try:
            suppress = self._suppress(results, points, grid)
            out = merge_prepared(
                to_numpy(vis),
                past(),
                grid,
                safety_margin=self.safety_margin,
                suppress=suppress)
        except SSCDataError:
            raise
        except ValueError as e:
            raise ValueError(f'RaycastVisibilityMultiFrame: frame '
                             f'{_frame(results)}: {e}') from e
        results['visibility'] = torch.from_numpy(out) if is_tensor else out
        return results

    # ------------------------------------------------------------------ #
    # priors cache hooks (CachedPriors)
    def cache_spec(self) -> dict:
        """Result-affecting settings beyond ``RaycastVisibility``'s."""
        return dict(
            num_past=self.num_past,
            stride=self.stride,
            moving=self.moving,
            moving_radius=self.moving_radius,
            moving_radius_z=self.moving_radius_z,
            max_past_points=self.max_past_points,
            past_ray_cell=self.past_ray_cell)

    def cache_source(self, results: dict) -> dict:
        """Per-frame source key: the past frame ids used."""
        return dict(past_frames=self.past_frames(results))

    def cache_inputs(self, results: dict) -> dict:
        """Identities of the files read beyond the frame's own inputs."""
        frames = self.past_frames(results)
        if not frames:
            return {}
        seq, t = self._ids(results)
        root = _data_root(results)
        files: List[Optional[str]] = [
            results.get('poses_path') or layout.poses_path(root, seq),
            results.get('calib_path') or layout.calib_path(root, seq)
        ]
        files += [layout.scan_path(root, seq, f) for f in frames]
        if self.moving == 'labels':
            files += [layout.point_label_path(root, seq, f) for f in frames]
            files.append(
                results.get('pts_semantic_mask_path')
                or layout.point_label_path(root, seq, t))
        return dict(past_files=[file_identity(f)[1] for f in files])

    def __repr__(self) -> str:
        return (f'{type(self).__name__}(num_past={self.num_past}, '
                f'stride={self.stride}, delta={self.delta}, '
                f'safety_margin={self.safety_margin}, moving={self.moving!r}'
                f', moving_radius={self.moving_radius}, '
                f'max_past_points={self.max_past_points}, '
                f'past_ray_cell={self.past_ray_cell})')
