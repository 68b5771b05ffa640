"""The three input priors: pseudo-labels, ray-cast visibility, prior grid.

:class:`LoadPseudoLabels`, :class:`RaycastVisibility` and
:class:`BuildPriorTensor` run in this order after ``LoadLidarScan`` (any
scope; from another one ``type='sscp.<Name>'``). Each uses
``SEMANTIC_KITTI_GRID`` (or its own ``grid``) with the frame's
``results['z_offset']``, else its ``z_offset`` argument
(:func:`resolve_grid`). The pipeline: README "The priors in your
pipeline"; every option: docs/priors.md#the-transforms.
"""
import io
import logging
import os.path as osp
from typing import Dict, Optional, Sequence, Union

import numpy as np
import torch
from mmcv.transforms import BaseTransform
from mmengine.fileio import get as fileio_get
from mmengine.logging import print_log

from ...core.grid import VoxelGrid
from ...core.grid_guard import (grid_z_range, in_grid_counts,
                                in_grid_counts_torch)
from ...core.label_map import SEMANTIC_KITTI
from ...core.prior_states import (RELEASE_NUM_STATES, VISIBILITY_EMPTY,
                                  VISIBILITY_OCCUPIED, VISIBILITY_UNKNOWN,
                                  num_prior_states)
from ...fileio import SSCDataError, read_point_labels
from ...ops.raycast import (ORACLE_IGNORE_MODES, check_raycast_args,
                            oracle_visibility, raycast_visibility,
                            raycast_visibility_torch, set_threads)
from ...ops.release_priors import (release_free_space, release_point_voxels,
                                   release_prior)
from ...ops.voxel_vote import build_prior, prior_to_onehot
from ...registry import TRANSFORMS
from ...utils.arrays import to_numpy

__all__ = [
    'LoadPseudoLabels', 'RaycastVisibility', 'BuildPriorTensor', 'resolve_grid'
]

GridLike = Optional[Union[VoxelGrid, Dict]]


def resolve_grid(results: dict,
                 grid: GridLike = None,
                 z_offset: int = 0) -> VoxelGrid:
    """The grid a transform must use for ``results``.

    Args:
        results: Transform input; its ``z_offset`` wins when present (and
            not ``None``).
        grid: A :class:`VoxelGrid`, a dict of its fields, or ``None`` for
            ``SEMANTIC_KITTI_GRID``.
        z_offset: Fallback layer shift when ``results`` has none.

    Returns:
        VoxelGrid: the grid with the right ``z_offset``.

    Examples:
        >>> resolve_grid({'z_offset': 1}).z_offset
        1
    """
    return VoxelGrid.coerce(grid).for_results(results, z_offset)


def _frame(results: dict) -> str:
    return str(results.get('token', results.get('sample_idx', '?')))


def _get_points(results: dict, owner: str):
    if 'points' not in results:
        raise KeyError(f"{owner}: results of frame {_frame(results)} have no "
                       "'points' (add LoadLidarScan before it)")
    return results['points']


OUT_OF_GRID_MODES = ('raise', 'warn')


def _in_grid_counts(points, grid: VoxelGrid, origin: Sequence[float]):
    """:func:`~sscp_plugin.core.grid_guard.in_grid_counts` of a scan; CUDA
    tensors are checked on their device."""
    if isinstance(points, torch.Tensor) and points.device.type != 'cpu':
        return in_grid_counts_torch(points, grid, origin)
    return in_grid_counts(to_numpy(points), grid, origin)


def _span(points) -> str:
    xyz = to_numpy(points)[:, :3].astype(np.float64)
    xyz = xyz[np.isfinite(xyz).all(axis=1)]
    return ' '.join(
        f'{a} [{lo:.1f}, {hi:.1f}]'
        for a, lo, hi in zip('xyz', xyz.min(axis=0), xyz.max(axis=0)))


def _check_in_grid(results: dict, points, grid: VoxelGrid,
                   origin: Sequence[float], owner: str, policy: str) -> None:
    """Raise (``policy='raise'``) or warn when a scan with valid returns has
    none inside the grid: its priors would be all UNKNOWN.

    A scan without any valid return is left to ``LoadLidarScan(empty=...)``.
    """
    if getattr(points, 'ndim', 0) != 2 or points.shape[1] < 3:
        return  # the ops raise their own shape error
    found, n_valid = _in_grid_counts(points, grid, origin)
    if found or n_valid == 0:
        return
    z_lo, z_hi = grid_z_range(grid)
    (x0, y0, _), (x1, y1, _) = grid.min_bound, grid.max_bound
    src = results.get('lidar_path')
    where = f'frame {_frame(results)}' + (f' ({src})' if src else '')
    msg = (f'{owner}: {where}: none of its {n_valid} valid points lies '
           f'inside the grid (x [{x0:g}, {x1:g}) y [{y0:g}, {y1:g}) z '
           f'[{z_lo:g}, {z_hi:g}) m with z_offset={grid.z_offset}); the '
           f'points span {_span(points)} m, so the priors would be all '
           'UNKNOWN. The scan is probably in another frame or unit (the '
           'grid is in the velodyne frame, metres), or the grid / z_offset '
           'is wrong for the data (tools/check_dataset.py checks z_offset)')
    if policy == 'raise':
        raise SSCDataError(msg + f"; set {owner}(out_of_grid='warn') to "
                           'accept such frames')
    print_log(
        msg + '; continuing (out_of_grid=\'warn\')',
        logger='current',
        level=logging.WARNING)


# --------------------------------------------------------------------------- #
@TRANSFORMS.register_module()
class LoadPseudoLabels(BaseTransform):
    """Load per-point semantic labels (ground truth or a segmenter's output).

    Sources:

    * ``'gt'`` — the oracle, ``labels/NNNNNN.label``
      (``pts_semantic_mask_path``), uint32, lower 16 bits = raw id →
      ``learning_map``;
    * ``'label'`` — a prediction tree ``ROOT/sequences/XX/predictions/
      NNNNNN.label`` (``pseudo_label_path``): uint32 raw ids, the format
      WaffleIron and Pointcept's SemanticKITTI submission writer produce
      (argmax through ``learning_map_inv``), mapped with ``learning_map``;
    * ``'npy'`` — per-point ids in a ``.npy`` (Pointcept ``*_pred.npy``,
      OpenPCSeg style). ``label_space='train'``: values are train ids 0..19
      (0 = unlabelled); ``label_space='train_no_unlabeled'``: values 0..18
      mean classes 1..19 (what Pointcept / OpenPCSeg predict: they drop the
      unlabelled class and argmax over 19 logits), so 1 is added;
    * ``'probs'`` — per-point class scores ``(N, 19)`` in a ``.npy`` or
      ``.npz`` (column c = class c + 1, e.g. PaSCo's WaffleIron ``vote``):
      labels = argmax + 1, and the scores themselves become
      ``pts_semantic_prob`` (a soft prior, beyond the paper).

    The label map is ``results['label_map']`` (set by the dataset) or
    SemanticKITTI's.

    Required Keys:
        - points
        - pts_semantic_mask_path (``source='gt'``) or pseudo_label_path
        - label_map (optional)

    Added Keys:
        - pts_semantic_mask: (N,) int64 train ids 0..C (0 = unlabelled).
        - pts_semantic_prob: (N, C) float32 (``source='probs'`` only).

    Args:
        source: ``'gt'``, ``'label'``, ``'npy'`` or ``'probs'``.
        label_space: For ``'npy'``: ``'train'`` or ``'train_no_unlabeled'``.
        missing: ``'raise'`` (default) or ``'unknown'``: a frame without the
            file gets every point unlabelled (and uniform scores for
            ``'probs'``), with a logged warning.
        npz_key: Array name inside an ``.npz``; ``None`` = its only array.
        backend_args: mmengine file backend arguments.

    Raises:
        SSCDataError: missing file (with ``missing='raise'``), unreadable
            file, a count different from ``len(points)``, or values outside
            the label space — always naming the file.

    Examples:
        >>> t = LoadPseudoLabels('npy', label_space='train_no_unlabeled')
        >>> t.source, t.label_space
        ('npy', 'train_no_unlabeled')
    """

    SOURCES = ('gt', 'label', 'npy', 'probs')
    LABEL_SPACES = ('train', 'train_no_unlabeled')

    def __init__(self,
                 source: str = 'label',
                 label_space: str = 'train',
                 missing: str = 'raise',
                 npz_key: Optional[str] = None,
                 backend_args: Optional[dict] = None) -> None:
        if source not in self.SOURCES:
            raise ValueError(f'source must be one of {self.SOURCES}, got '
                             f'{source!r}')
        if label_space not in self.LABEL_SPACES:
            raise ValueError(f'label_space must be one of {self.LABEL_SPACES}'
                             f', got {label_space!r}')
        if missing not in ('raise', 'unknown'):
            raise ValueError(f"missing must be 'raise' or 'unknown', got "
                             f'{missing!r}')
        self.source = source
        self.label_space = label_space
        self.missing = missing
        self.npz_key = npz_key
        self.backend_args = backend_args

    @property
    def path_key(self) -> str:
        """The data-info key holding this source's file path."""
        return 'pts_semantic_mask_path' if self.source == 'gt' \
            else 'pseudo_label_path'

    # ------------------------------------------------------------------ #
    def _load_array(self, path: str) -> np.ndarray:
        try:
            data = fileio_get(path, backend_args=self.backend_args)
        except (OSError, ValueError) as e:
            raise SSCDataError(f'{path}: cannot read ({e})') from e
        try:
            if data[:6] == b'\x93NUMPY':
                return np.load(io.BytesIO(data), allow_pickle=False)
            if data[:2] == b'PK':
                with np.load(io.BytesIO(data), allow_pickle=False) as npz:
                    keys = list(npz.keys())
                    if self.npz_key is not None:
                        if self.npz_key not in keys:
                            raise SSCDataError(
                                f'{path}: no array {self.npz_key!r} in the '
                                f'.npz (it holds {keys})')
                        return npz[self.npz_key]
                    if len(keys) != 1:
                        raise SSCDataError(
                            f'{path}: the .npz holds {keys}; set npz_key to '
                            'the per-point array')
                    return npz[keys[0]]
        except SSCDataError:
            raise
        except Exception as e:  # noqa: BLE001 - numpy/zipfile/zlib errors
            # a damaged .npz raises zipfile.BadZipFile or zlib.error, not
            # ValueError (found by tests/test_fileio/test_fuzz_readers.py)
            raise SSCDataError(f'{path}: not a valid .npy/.npz file '
                               f'({type(e).__name__}: {e})') from e
        raise SSCDataError(f'{path}: not a .npy or .npz file (unknown magic '
                           f'bytes {data[:6]!r})')

    def _missing(self, results: dict, path: Optional[str], n: int,
                 num_classes: int) -> dict:
        what = (f'{path}: file not found' if path is not None else
                f'frame {_frame(results)} has no {self.path_key!r}')
        if self.missing == 'raise':
            hint = ('check the dataset\'s pseudo_label_root / '
                    'pseudo_label_pattern (one file per frame, e.g. '
                    'ROOT/sequences/XX/predictions/NNNNNN.label)'
                    if self.path_key == 'pseudo_label_path' else
                    'the frame has no labels/NNNNNN.label')
            raise SSCDataError(
                f'{type(self).__name__}(source={self.source!r}): {what}; '
                f"{hint}, or set missing='unknown' to mark the frame's points "
                'unlabelled (logged)')
        print_log(
            f'{type(self).__name__}: {what}; marking all {n} points '
            'unlabelled',
            logger='current',
            level=30)
        results['pts_semantic_mask'] = np.zeros(n, dtype=np.int64)
        if self.source == 'probs':
            results['pts_semantic_prob'] = np.full((n, num_classes),
                                                   1.0 / num_classes,
                                                   dtype=np.float32)
        return results

    def transform(self, results: dict) -> dict:
        """Add ``pts_semantic_mask`` (and ``pts_semantic_prob``)."""
        n = int(_get_points(results, type(self).__name__).shape[0])
        label_map = results.get('label_map', SEMANTIC_KITTI)
        num_classes = label_map.num_classes - 1
        path = results.get(self.path_key)
        if path is None or ('://' not in str(path) and not osp.isfile(path)):
            return self._missing(results, path, n, num_classes)
        if self.source in ('gt', 'label'):
            raw = read_point_labels(
                path, num_points=n, backend_args=self.backend_args)
            try:
                labels = label_map.raw_to_train(raw, source=path)
            except ValueError as e:
                raise SSCDataError(str(e)) from e
            results['pts_semantic_mask'] = labels.astype(np.int64)
            return results
        arr = self._load_array(path)
        if self.source == 'npy':
            if arr.ndim == 2 and arr.shape[1] == 1:
                arr = arr[:, 0]
            if arr.ndim != 1:
                raise SSCDataError(f'{path}: per-point labels must be (N,), '
                                   f'got shape {arr.shape} (use '
                                   "source='probs' for (N, C) scores)")
            if arr.dtype.kind not in 'iu':
                raise SSCDataError(f'{path}: per-point labels must be '
                                   f'integers, got dtype {arr.dtype}')
            if arr.shape[0] != n:
                raise SSCDataError(f'{path}: {arr.shape[0]} labels for a '
                                   f'scan of {n} points')
            labels = arr.astype(np.int64)
            hi = num_classes if self.label_space == 'train' \
                else num_classes - 1
            if labels.size and (labels.min() < 0 or labels.max() > hi):
                raise SSCDataError(
                    f'{path}: labels span [{labels.min()}, {labels.max()}] '
                    f'but label_space={self.label_space!r} allows 0..{hi}')
            if self.label_space == 'train_no_unlabeled':
                labels = labels + 1
            results['pts_semantic_mask'] = labels
            return results
        # probs
        if arr.ndim != 2 or arr.shape[1] != num_classes:
            raise SSCDataError(f'{path}: per-point scores must be (N, '
                               f'{num_classes}), got shape {arr.shape}')
        if arr.shape[0] != n:
            raise SSCDataError(f'{path}: {arr.shape[0]} score rows for a '
                               f'scan of {n} points')
        if arr.dtype.kind != 'f':
            raise SSCDataError(f'{path}: scores must be floats, got dtype '
                               f'{arr.dtype}')
        prob = np.ascontiguousarray(arr, dtype=np.float32)
        if not np.isfinite(prob).all():
            raise SSCDataError(f'{path}: scores contain NaN or inf')
        results['pts_semantic_mask'] = (np.argmax(prob, axis=1) + 1).astype(
            np.int64)
        results['pts_semantic_prob'] = prob
        return results

    def __repr__(self) -> str:
        return (f'{type(self).__name__}(source={self.source!r}, '
                f'label_space={self.label_space!r}, '
                f'missing={self.missing!r})')


# --------------------------------------------------------------------------- #
@TRANSFORMS.register_module()
class RaycastVisibility(BaseTransform):
    """Visibility prior: ray-cast free space from the sensor.

    One ray per point from ``origin``; markers every ``delta`` metres
    (``k·delta`` for ``k >= 1`` while ``k·delta < range``), markers and
    returns clipped to the grid individually (rays to points outside the grid
    still mark their in-grid part). A voxel is OCCUPIED (2) iff it holds a
    return, EMPTY (1) iff it holds a marker, no return, and lies outside the
    safety volume (occupied voxels dilated by a ``safety_margin``³ cube;
    0 or 1 = no dilation), UNKNOWN (0) otherwise. Non-finite and zero-range
    points are dropped; an empty scan gives all UNKNOWN.

    A scan whose valid points all lie outside the grid would give a grid
    without any OCCUPIED voxel: that means wrong data (another frame or
    unit) or a wrong grid / ``z_offset`` -- real SemanticKITTI scans put
    about half of their points inside the grid -- so by default
    (``out_of_grid='raise'``) it raises :class:`SSCDataError` naming the
    frame and scan file, with the points' extent and the grid's bounds.
    ``out_of_grid='warn'`` logs that message as a warning and goes on.

    Modes (which one each config uses: ``configs/README.md``):

    * ``'ours'`` — the ray cast above, the paper's visibility prior
      (``safety_margin`` default 5: the ICIP paper's 5×5×5 safety volume).
    * ``'oracle'`` — the ICIP paper's visibility oracle (Tab. 2 rows (c),
      (f): "perfect knowledge of empty space"), the ``vis-gt`` configs. No
      rays: every voxel whose GT is empty (``gt_ssc == 0``) is EMPTY whether
      a ray crossed it or not, voxels holding a return are OCCUPIED (also
      where GT says empty), everything else (GT-occupied without a return,
      GT-ignored 255) is UNKNOWN. ``delta`` and ``safety_margin`` play no
      part: no margin can turn a GT-empty voxel into UNKNOWN
      (:func:`~sscp_plugin.ops.oracle_visibility`).
    * ``'denoised'`` — the journal extension's oracle, the ``vis-dn``
      configs: the ray cast of ``'ours'``, then EMPTY voxels that GT marks
      occupied (``gt_ssc`` in 1..19) become UNKNOWN ("GT only purges
      false-empty markers"). GT voxels of 255 mix invalid (never observed)
      voxels with occupied voxels of ignored classes, so by default
      (``oracle_ignore='unknown'``) they are demoted too;
      ``oracle_ignore='keep'`` leaves them EMPTY. ``safety_margin`` default
      0: the journal ran it without the dilation, as its default prior
      (dense, no dilation), which it found slightly better than the ICIP
      paper's 5×5×5 volume.

    * ``'release'`` — the SSC-Priors release's ``'dense'`` visibility
      (astra-vision/SSC-Priors @a6690b3; ``ops/release_priors.py``):
      samples every ``delta`` from the sensor itself (t = 0) while
      ``t < |p| - delta``, float32 indices, points on the grid's max faces
      dropped, **no safety volume** (``safety_margin`` must be None or 0/1).
      Also adds ``free_space`` (the voxels holding a sample, occupied ones
      included), which ``BuildPriorTensor(coding='release')`` needs: there a
      voxel whose points are all unlabelled is EMPTY when a sample fell in
      it. The ICIP paper's text describes ``'ours'`` (5×5×5 volume); the
      released code runs ``'release'``.

    Both oracles leak GT: use them for upper bounds only, never to train a
    model evaluated without them.

    If ``points`` is a CUDA tensor the torch path runs on that device and
    ``visibility`` is a CUDA uint8 tensor; a CPU tensor gives a CPU tensor;
    a numpy array a numpy array. Both paths give identical grids.

    Required Keys:
        - points
        - z_offset (optional)
        - gt_ssc (``mode='oracle'`` or ``'denoised'``)

    Added Keys:
        - visibility: uint8 ``[x, y, z]``; 0 unknown, 1 empty, 2 occupied.
        - free_space: uint8 ``[x, y, z]`` (``mode='release'`` only).

    Args:
        delta: Marker spacing in metres (the paper: 0.2 = the voxel size).
        safety_margin: Safety-cube edge in voxels (odd, or 0/1 for none);
            ``None`` = the mode's default (5 ``'ours'``, 0 ``'denoised'``;
            unused by ``'oracle'``).
        origin: Sensor position in the velodyne frame.
        mode: ``'ours'``, ``'oracle'`` (ICIP), ``'denoised'`` (journal) or
            ``'release'`` (the released code's).
        oracle_ignore: ``'unknown'`` or ``'keep'`` (``'denoised'`` only,
            see above).
        z_offset: Grid layer shift used when ``results`` has no ``z_offset``.
        grid: Grid geometry (VoxelGrid or dict of its fields); default
            ``SEMANTIC_KITTI_GRID``.
        backend: ``'auto'`` (torch for CUDA tensors, numba otherwise),
            ``'numba'`` or ``'torch'`` (on the points' device).
        parallel: Multi-threaded numba marker kernel (fork-safe threading
            layer, see :mod:`sscp_plugin.ops.raycast`). Set ``False`` when
            the data loader already runs one worker per core.
        num_threads: numba threads for this process (``None`` = numba's
            default, all cores).
        out_of_grid: ``'raise'`` or ``'warn'`` for a scan with no valid
            point inside the grid (see above).

    Raises:
        SSCDataError: no valid point inside the grid (``out_of_grid=
            'raise'``).
        ValueError: malformed points or ``gt_ssc``, naming the frame.

    Examples:
        >>> import numpy as np
        >>> t = RaycastVisibility(safety_margin=0)
        >>> out = t(dict(points=np.array([[1.0, 0.05, 0.05, 0.]], np.float32)))
        >>> out['visibility'][:6, 128, 10].tolist()
        [1, 1, 1, 1, 1, 2]
    """

    MODES = ('ours', 'oracle', 'denoised', 'release')
    #: ``safety_margin=None`` resolves to these (the ICIP paper's 5×5×5
    #: volume for our prior, the journal's no-dilation for its oracle).
    DEFAULT_SAFETY_MARGIN = dict(ours=5, oracle=0, denoised=0, release=0)
    BACKENDS = ('auto', 'numba', 'torch')

    def __init__(self,
                 delta: float = 0.2,
                 safety_margin: Optional[int] = None,
                 origin: Sequence[float] = (0.0, 0.0, 0.0),
                 mode: str = 'ours',
                 oracle_ignore: str = 'unknown',
                 z_offset: int = 0,
                 grid: GridLike = None,
                 backend: str = 'auto',
                 parallel: bool = True,
                 num_threads: Optional[int] = None,
                 out_of_grid: str = 'raise') -> None:
        if mode not in self.MODES:
            raise ValueError(f'mode must be one of {self.MODES}, got {mode!r}')
        if mode == 'release' and safety_margin not in (None, 0, 1):
            raise ValueError(
                "RaycastVisibility(mode='release') has no safety volume (the "
                f'released code has none): got safety_margin={safety_margin};'
                " set it to None, or use mode='ours' for the paper's volume")
        if safety_margin is None or mode == 'oracle':
            # the ICIP oracle casts no rays: a margin (e.g. the dataset
            # base's 5) has nothing to act on
            safety_margin = self.DEFAULT_SAFETY_MARGIN[mode]
        self.delta, self.safety_margin, self.origin = check_raycast_args(
            delta, safety_margin, origin)
        if out_of_grid not in OUT_OF_GRID_MODES:
            raise ValueError(f'out_of_grid must be one of '
                             f'{OUT_OF_GRID_MODES}, got {out_of_grid!r}')
        self.out_of_grid = out_of_grid
        if oracle_ignore not in ORACLE_IGNORE_MODES:
            raise ValueError(f'oracle_ignore must be one of '
                             f'{ORACLE_IGNORE_MODES}, got {oracle_ignore!r}')
        if backend not in self.BACKENDS:
            raise ValueError(f'backend must be one of {self.BACKENDS}, got '
                             f'{backend!r}')
        if mode == 'release' and any(self.origin):
            raise ValueError("RaycastVisibility(mode='release') casts from "
                             'the origin of the points\' frame, as the '
                             f'released code; got origin={self.origin}')
        self.mode = mode
        self.oracle_ignore = oracle_ignore
        self.z_offset = int(z_offset)
        self.grid = grid
        resolve_grid({}, grid, z_offset)  # validate now, not per frame
        self.backend = backend
        self.parallel = bool(parallel)
        self.num_threads = num_threads

    def transform(self, results: dict) -> dict:
        """Add ``visibility``."""
        points = _get_points(results, type(self).__name__)
        grid = resolve_grid(results, self.grid, self.z_offset)
        _check_in_grid(results, points, grid, self.origin,
                       type(self).__name__, self.out_of_grid)
        if self.mode == 'release':
            return self._release(results, points, grid)
        gt = None
        if self.mode != 'ours':
            if results.get('gt_ssc') is None:
                raise KeyError(
                    f'RaycastVisibility(mode={self.mode!r}): frame '
                    f"{_frame(results)} has no 'gt_ssc' (add LoadSSCTarget "
                    'before RaycastVisibility)')
            gt = results['gt_ssc']
        if self.mode == 'oracle':
            try:
                results['visibility'] = oracle_visibility(
                    points, gt, grid, self.origin)
            except ValueError as e:
                raise ValueError(f'RaycastVisibility: frame '
                                 f'{_frame(results)}: {e}') from e
            return results
        kw = dict(
            grid=grid,
            delta=self.delta,
            safety_margin=self.safety_margin,
            origin=self.origin,
            gt_ssc=gt,
            oracle_ignore=self.oracle_ignore)
        is_tensor = isinstance(points, torch.Tensor)
        use_torch = self.backend == 'torch' or (self.backend == 'auto'
                                                and is_tensor and
                                                points.device.type != 'cpu')
        try:
            if use_torch:
                pts = points if is_tensor else torch.from_numpy(
                    np.asarray(points))
                vis = raycast_visibility_torch(pts, **kw)
                if not is_tensor:
                    vis = vis.numpy()
            else:
                set_threads(self.num_threads)
                vis = raycast_visibility(
                    to_numpy(points), parallel=self.parallel, **kw)
                if is_tensor:
                    vis = torch.from_numpy(vis)
        except ValueError as e:
            raise ValueError(f'RaycastVisibility: frame {_frame(results)}: '
                             f'{e}') from e
        results['visibility'] = vis
        return results

    def _release(self, results: dict, points, grid: VoxelGrid) -> dict:
        """``visibility`` and ``free_space`` by the release's rules."""
        xyz = to_numpy(points)
        if xyz.ndim != 2 or xyz.shape[1] < 3:
            raise ValueError(f'RaycastVisibility: frame {_frame(results)}: '
                             f'points must be (N, >=3), got {xyz.shape}')
        free = release_free_space(xyz, grid, self.delta, self.num_threads)
        flat, _ = release_point_voxels(xyz, grid)
        vis = np.where(
            free.reshape(-1) > 0, VISIBILITY_EMPTY,
            VISIBILITY_UNKNOWN).astype(np.uint8)
        vis[flat] = VISIBILITY_OCCUPIED
        vis = vis.reshape(grid.dims)
        if isinstance(points, torch.Tensor):
            vis, free = torch.from_numpy(vis), torch.from_numpy(free)
        results['visibility'] = vis
        results['free_space'] = free
        return results

    def __repr__(self) -> str:
        return (f'{type(self).__name__}(delta={self.delta}, '
                f'safety_margin={self.safety_margin}, origin={self.origin}, '
                f'mode={self.mode!r}, backend={self.backend!r})')


# --------------------------------------------------------------------------- #
@TRANSFORMS.register_module()
class BuildPriorTensor(BaseTransform):
    """Assemble the prior grid ``V`` from pseudo-labels and visibility.

    State ids (see :mod:`sscp_plugin.core.prior_states`; one-hot channel
    order = state order):

    * ``semantic=True``: class c in 1..C → c - 1, EMPTY = C, UNKNOWN = C + 1
      (C + 2 = 21 states). Without visibility the EMPTY state is kept but
      never written, so both semantic variants share one 21-state layout.
    * ``semantic=False, visibility=True``: OCCUPIED 0, EMPTY 1, UNKNOWN 2.
    * ``semantic=False, visibility=False``: the vanilla baseline, OCCUPIED 0,
      UNKNOWN 1 (binary occupancy = channel 0).

    Occupied voxels are those holding a return (the visibility grid's
    occupied voxels when ``visibility`` is in ``results``, else the valid
    points voxelized here with the same rule). With semantics an occupied
    voxel takes the majority vote of its labelled points (0 = unlabelled
    does not vote), ties → smallest class id; a voxel with only unlabelled
    points is occupied but class-less and gets UNKNOWN.

    When it voxelizes the points itself (no ``visibility`` in ``results``),
    a scan with valid points but none inside the grid is handled as in
    :class:`RaycastVisibility` (``out_of_grid``: raise by default, or warn).

    ``coding='release'`` builds the SSC-Priors release's input grid instead
    (its ``priors.build_input``, voxel for voxel; release state ids of
    :mod:`sscp_plugin.core.prior_states`: EMPTY 0, class c → c, UNKNOWN 20,
    21 states for all four inputs): its float32 voxelization, every point of
    class 1 without semantics, and with ``visibility=True`` the
    ``free_space`` of ``RaycastVisibility(mode='release')`` (UNKNOWN
    everywhere, EMPTY where a free-space sample fell, then the voxels with a
    labelled point their class); without visibility EMPTY everywhere, the
    voxels with a labelled point their class, the other occupied ones
    UNKNOWN.

    ``encoding='index'`` gives a uint8 grid (2 MiB): expand it to one-hot on
    the device (the model's data preprocessor). ``'onehot'`` gives float32
    ``(S, X, Y, Z)`` (176 MiB for 21 states) for other pipelines.

    Required Keys:
        - points (with semantics, or without a visibility grid)
        - pts_semantic_mask (``semantic=True``)
        - visibility (``visibility=True``; optional otherwise)
        - free_space (``coding='release'`` with ``visibility=True``)
        - z_offset (optional), label_map (optional)

    Added Keys:
        - prior: uint8 ``[x, y, z]`` or float32 ``(S, X, Y, Z)``.
        - num_states: int, S.

    Args:
        semantic: Semantic prior on.
        visibility: Visibility prior on.
        encoding: ``'index'`` or ``'onehot'``.
        coding: ``'states'`` (ours, above) or ``'release'``.
        origin: Sensor position (zero-range points are not returns), as in
            RaycastVisibility.
        z_offset: Grid layer shift used when ``results`` has no ``z_offset``.
        grid: Grid geometry (VoxelGrid or dict); default SemanticKITTI's.
        out_of_grid: ``'raise'`` or ``'warn'`` for a scan with no valid
            point inside the grid (checked only without a visibility grid).

    Raises:
        SSCDataError: no valid point inside the grid (``out_of_grid=
            'raise'``).
        KeyError: a required key is missing (names the transform to add).
        ValueError: malformed inputs, naming the frame.

    Examples:
        >>> BuildPriorTensor(semantic=False, visibility=False).num_states
        2
    """

    def __init__(self,
                 semantic: bool = True,
                 visibility: bool = True,
                 encoding: str = 'index',
                 origin: Sequence[float] = (0.0, 0.0, 0.0),
                 z_offset: int = 0,
                 grid: GridLike = None,
                 out_of_grid: str = 'raise',
                 coding: str = 'states') -> None:
        if coding not in ('states', 'release'):
            raise ValueError(f"coding must be 'states' or 'release', got "
                             f'{coding!r}')
        self.coding = coding
        if encoding not in ('index', 'onehot'):
            raise ValueError(f"encoding must be 'index' or 'onehot', got "
                             f'{encoding!r}')
        if out_of_grid not in OUT_OF_GRID_MODES:
            raise ValueError(f'out_of_grid must be one of '
                             f'{OUT_OF_GRID_MODES}, got {out_of_grid!r}')
        self.out_of_grid = out_of_grid
        self.semantic = bool(semantic)
        self.visibility = bool(visibility)
        self.encoding = encoding
        self.origin = check_raycast_args(1.0, 0, origin)[2]
        self.z_offset = int(z_offset)
        self.grid = grid
        resolve_grid({}, grid, z_offset)

    @property
    def num_states(self) -> int:
        """S for SemanticKITTI (19 classes); per frame from its label map."""
        if self.coding == 'release':
            return RELEASE_NUM_STATES
        return num_prior_states(self.semantic, self.visibility, 19)

    def transform(self, results: dict) -> dict:
        """Add ``prior`` and ``num_states``."""
        name = type(self).__name__
        grid = resolve_grid(results, self.grid, self.z_offset)
        num_classes = results.get('label_map', SEMANTIC_KITTI).num_classes - 1
        vis = results.get('visibility')
        if self.visibility and vis is None:
            raise KeyError(f"{name}(visibility=True): frame {_frame(results)}"
                           " has no 'visibility' (add RaycastVisibility "
                           'before BuildPriorTensor)')
        points = labels = None
        if self.semantic or vis is None:
            points = to_numpy(_get_points(results, name))
        if vis is None:
            _check_in_grid(results, points, grid, self.origin, name,
                           self.out_of_grid)
        if self.semantic:
            if 'pts_semantic_mask' not in results:
                raise KeyError(f"{name}(semantic=True): frame "
                               f"{_frame(results)} has no 'pts_semantic_mask'"
                               ' (add LoadPseudoLabels before it)')
            labels = to_numpy(results['pts_semantic_mask'])
        if self.coding == 'release':
            return self._release(results, grid, points, labels, num_classes)
        try:
            prior = build_prior(
                grid,
                points,
                labels,
                visibility=None if vis is None else to_numpy(vis),
                semantic=self.semantic,
                num_classes=num_classes,
                origin=self.origin,
                use_empty=self.visibility)
        except ValueError as e:
            raise ValueError(f'{name}: frame {_frame(results)}: {e}') from e
        num_states = num_prior_states(self.semantic, self.visibility,
                                      num_classes)
        if self.encoding == 'onehot':
            prior = prior_to_onehot(prior, num_states)
        results['prior'] = prior
        results['num_states'] = num_states
        return results

    def _release(self, results: dict, grid: VoxelGrid, points, labels,
                 num_classes: int) -> dict:
        """``prior`` by the release's rules (``coding='release'``)."""
        name = type(self).__name__
        free = None
        if self.visibility:
            if results.get('free_space') is None:
                raise KeyError(
                    f"{name}(coding='release', visibility=True): frame "
                    f"{_frame(results)} has no 'free_space' (add "
                    "RaycastVisibility(mode='release') before it)")
            free = to_numpy(results['free_space'])
        if points is None:
            points = to_numpy(_get_points(results, name))
        try:
            prior = release_prior(grid, points, labels, free, num_classes)
        except ValueError as e:
            raise ValueError(f'{name}: frame {_frame(results)}: {e}') from e
        num_states = num_classes + 2
        if self.encoding == 'onehot':
            prior = prior_to_onehot(prior, num_states)
        results['prior'] = prior
        results['num_states'] = num_states
        return results

    def __repr__(self) -> str:
        return (f'{type(self).__name__}(semantic={self.semantic}, '
                f'visibility={self.visibility}, encoding={self.encoding!r}, '
                f'coding={self.coding!r})')
