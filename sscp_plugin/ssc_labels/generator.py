"""SSC ground truth from labelled scan sequences, by SemanticKITTI's rules.

For a sequence with ``velodyne/``, ``labels/``, ``poses.txt`` and
``calib.txt`` this builds, for every selected frame, the four ``voxels/``
files of the release (``.bin``, ``.label``, ``.occluded``, ``.invalid``)
from the frame's scan and the later scans of its window, moved into its
velodyne frame through the camera poses, in float32 like the official tool
(its 4 x 4 pose inverse included: :func:`_inv_f32`); :mod:`.kernels` has
the voxel rules, ``layout='v1.0'`` writes the old v1.0 layout. The rules:
docs/ssc_labels.md#the-rules-the-official-tools-checked-against-the-release.
"""
import os
import os.path as osp
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np

from ..core.grid import SEMANTIC_KITTI_GRID, VoxelGrid
from ..fileio import (SSCDataError, layout, read_calib, read_point_labels,
                      read_poses, read_scan, write_voxel_labels,
                      write_voxel_mask)
from ..fileio.locks import WriterLock
from .kernels import invalid_grid, occlusion_grid, vote_labels

__all__ = [
    'VoxelizerRules', 'ScanSequence', 'SSCFrame', 'select_frames',
    'voxelize_frame', 'shift_v10', 'frame_is_complete', 'make_ssc_labels',
    'write_frame', 'LAYOUTS'
]

#: Lock file of a generator run in its output root (see WriterLock).
GENERATOR_LOCK = '.make_ssc_labels.lock'

#: Output layouts: ``v1.1`` (today's release), ``v1.0`` (shifted one element).
LAYOUTS = ('v1.1', 'v1.0')


@dataclass(frozen=True)
class VoxelizerRules:
    """The official generator's settings (its ``semantic_kitti.cfg``).

    Args:
        window: Later scans accumulated into a frame's target (70).
        stride: A target every ``stride``-th frame (5; 1 = every frame).
        min_range: Points closer to their sensor are dropped (2.5 m).
        max_range: Points farther from their sensor are dropped (70 m).
        hide_car: Drop points in the ego-car box -2 < x < 3, |y| < 2.
        joins: ``{label: (labels, ...)}`` joined into ``label`` for the
            ``ignore`` test only (the vote keeps the point's own id), as the
            official (``{0: (1,)}``: outlier counts as unlabelled).
        ignore: Labels (after joining) whose points are dropped (none).
    """

    window: int = 70
    stride: int = 5
    min_range: float = 2.5
    max_range: float = 70.0
    hide_car: bool = True
    joins: Dict[int, Tuple[int,
                           ...]] = field(default_factory=lambda: {0: (1, )})
    ignore: Tuple[int, ...] = ()

    def __post_init__(self) -> None:
        for name in ('window', 'stride'):
            value = getattr(self, name)
            if isinstance(
                    value,
                    bool) or not isinstance(value,
                                            (int, np.integer)) or value < 1:
                raise ValueError(
                    f'VoxelizerRules.{name} must be an int >= 1, got '
                    f'{value!r}' + (' (a frame needs later scans: the '
                                    'official tool skips a frame without '
                                    'them)' if name == 'window' else ''))
        if not 0 <= self.min_range < self.max_range:
            raise ValueError('VoxelizerRules: need 0 <= min_range < '
                             f'max_range, got {self.min_range}, '
                             f'{self.max_range}')

    def label_filter(self, labels: np.ndarray) -> np.ndarray:
        """Mask of the points the ``joins`` / ``ignore`` rules keep."""
        if not self.ignore:
            return np.ones(labels.shape, dtype=bool)
        mapped = labels.astype(np.int64)
        for target, sources in self.joins.items():
            mapped[np.isin(labels, sources)] = target
        return ~np.isin(mapped, self.ignore)


def select_frames(num_scans: int, stride: int) -> List[int]:
    """The frames the official tool writes: 0, stride, 2 stride, ... up to
    the last scan (its stride loop; ``stride = 1`` is every frame)."""
    return list(range(0, num_scans, stride))


def shift_v10(flat: np.ndarray) -> np.ndarray:
    """The v1.0 release's off-by-one write: element n goes to n + 1 (the
    first element is 0, the last one is lost): one layer up in the flat
    ``[x, y, z]`` array, the top layer wrapping to the next column, which
    ``tools/check_dataset.py`` detects as ``z_offset = 1``."""
    out = np.zeros_like(flat)
    out[1:] = flat[:-1]
    return out


def _mat_mul_f32(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """4 x 4 float32 product summed in the official order (k = 0 .. 3)."""
    a = a.astype(np.float32)
    b = b.astype(np.float32)
    out = a[:, 0:1] * b[0:1, :]
    for k in range(1, 4):
        out = out + a[:, k:k + 1] * b[k:k + 1, :]
    return out.astype(np.float32)


def _lanes(a: np.ndarray, b: np.ndarray, p: int, q: int, r: int,
           s: int) -> np.ndarray:
    """``[a[p], a[q], b[r], b[s]]`` (an SSE ``shufps``)."""
    return np.array([a[p], a[q], b[r], b[s]], dtype=np.float32)


def _low_high(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.array([a[0], a[1], b[0], b[1]], dtype=np.float32)  # movlhps


def _high_low(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.array([b[2], b[3], a[2], a[3]], dtype=np.float32)  # movhlps


def _inv_f32(m: np.ndarray) -> np.ndarray:
    """4 x 4 float32 inverse with the rounding of the official tool.

    The official tool inverts its float poses with Eigen, whose vectorized
    float 4 x 4 inverse (Eigen 3.4, SSE: 2 x 2 blocks, adjugates and one
    reciprocal of the determinant) rounds differently from a float64
    inverse in the last bit of some entries -- enough to move a few points
    across a voxel face. This is that sequence of float32 lane operations,
    so the inverse (tested bit for bit against compiled Eigen 3.4) and the
    files match the official ones.
    """
    m = np.asarray(m, dtype=np.float32)
    c0, c1, c2, c3 = m[:, 0], m[:, 1], m[:, 2], m[:, 3]  # column-major
    a, b = _low_high(c0, c1), _high_low(c1, c0)
    c, d = _low_high(c2, c3), _high_low(c3, c2)
    ab = _lanes(a, a, 3, 3, 0, 0) * b - (
        _lanes(a, a, 1, 1, 2, 2) * _lanes(b, b, 2, 3, 0, 1))
    dc = _lanes(d, d, 3, 3, 0, 0) * c - (
        _lanes(d, d, 1, 1, 2, 2) * _lanes(c, c, 2, 3, 0, 1))

    def det2(x):
        t = _lanes(x, x, 3, 3, 1, 1) * x
        return t - _high_low(t, t)

    da, db, dc_, dd = det2(a), det2(b), det2(c), det2(d)
    t = _lanes(dc, dc, 0, 2, 1, 3) * ab
    t = t + _high_low(t, t)
    t = t + _lanes(t, t, 1, 0, 0, 0)
    det = ((da * dd + db * dc_) - t)[0]
    rd = np.float32(1.0) / np.full(4, det, dtype=np.float32)
    i_d = _lanes(c, c, 0, 0, 2, 2) * _low_high(ab, ab)
    i_d = d * da[0] - (i_d + _lanes(c, c, 1, 1, 3, 3) * _high_low(ab, ab))
    i_a = _lanes(b, b, 0, 0, 2, 2) * _low_high(dc, dc)
    i_a = a * dd[0] - (i_a + _lanes(b, b, 1, 1, 3, 3) * _high_low(dc, dc))
    i_b = d * _lanes(ab, ab, 3, 0, 3, 0) - (
        _lanes(d, d, 1, 0, 3, 2) * _lanes(ab, ab, 2, 1, 2, 1))
    i_b = c * db[0] - i_b
    i_c = a * _lanes(dc, dc, 3, 0, 3, 0) - (
        _lanes(a, a, 1, 0, 3, 2) * _lanes(dc, dc, 2, 1, 2, 1))
    i_c = b * dc_[0] - i_c
    rd = rd * np.array([1, -1, -1, 1], dtype=np.float32)  # sign of lanes 1, 2
    i_a, i_b, i_c, i_d = i_a * rd, i_b * rd, i_c * rd, i_d * rd
    out = np.empty((4, 4), dtype=np.float32)
    out[:, 0] = _lanes(i_a, i_b, 3, 1, 3, 1)
    out[:, 1] = _lanes(i_a, i_b, 2, 0, 2, 0)
    out[:, 2] = _lanes(i_c, i_d, 3, 1, 3, 1)
    out[:, 3] = _lanes(i_c, i_d, 2, 0, 2, 0)
    return out


def _transform_f32(ap: np.ndarray, xyz: np.ndarray) -> np.ndarray:
    """``ap . (x, y, z, 1)`` in float32, summed in the official order."""
    out = xyz[:, 0:1] * ap[:3, 0]
    out = out + xyz[:, 1:2] * ap[:3, 1]
    out = out + xyz[:, 2:3] * ap[:3, 2]
    return out + ap[:3, 3]


@dataclass
class SSCFrame:
    """The four ``voxels/`` grids of one frame (``[x, y, z]``, v1.1 layout)
    and the seconds its steps took (``accumulate``, ``vote``,
    ``occlusion``, ``invalid``)."""

    bin: np.ndarray
    label: np.ndarray
    occluded: np.ndarray
    invalid: np.ndarray
    scans: List[int]
    timings: Dict[str, float]

    def files(self, layout_name: str = 'v1.1') -> Dict[str, np.ndarray]:
        """``{kind: flat array}`` as written for ``layout_name``."""
        out = dict(
            bin=self.bin.reshape(-1),
            label=self.label.reshape(-1),
            invalid=self.invalid.reshape(-1),
            occluded=self.occluded.reshape(-1))
        if layout_name == 'v1.0':
            out = {k: shift_v10(v) for k, v in out.items()}
        return out


class ScanSequence:
    """One sequence's scans, point labels and velodyne-frame poses.

    Checks at construction: scans numbered 0 .. N-1 without gaps, a label
    file for every scan, at least N poses, a ``Tr`` in ``calib.txt``. Point
    counts of a scan and its labels are checked when the scan is read.
    Filtered scans are kept in a small cache, so neighbouring frames of one
    worker read each scan once.

    Args:
        data_root: The folder that holds ``sequences/``.
        sequence: Sequence id.
        rules: The generator's rules.
        cache_size: Scans kept in memory (``window + 2`` by default).
    """

    def __init__(self,
                 data_root: str,
                 sequence,
                 rules: VoxelizerRules = VoxelizerRules(),
                 cache_size: Optional[int] = None) -> None:
        self.data_root = data_root
        self.sequence = layout.sequence_id(sequence)
        self.rules = rules
        seq_dir = layout.sequence_dir(data_root, self.sequence)
        if not osp.isdir(seq_dir):
            raise SSCDataError(f'{seq_dir}: sequence directory not found')
        frames = layout.list_frames(seq_dir, 'velodyne')
        if not frames:
            raise SSCDataError(f'{osp.join(seq_dir, "velodyne")}: no scans '
                               '(NNNNNN.bin) found')
        expected = [layout.frame_id(i) for i in range(len(frames))]
        if frames != expected:
            gap = next(e for f, e in zip(frames + [None], expected) if f != e)
            raise SSCDataError(
                f'{osp.join(seq_dir, "velodyne")}: the {len(frames)} scans '
                f'must be numbered '
                f'000000 .. {len(frames) - 1:06d} without gaps (the poses '
                f'are matched by position); {gap}.bin is missing')
        self.num_scans = len(frames)
        labels = set(layout.list_frames(seq_dir, 'labels'))
        missing = [f for f in frames if f not in labels]
        if missing:
            raise SSCDataError(
                f'{osp.join(seq_dir, "labels")}: {len(missing)} of '
                f'{len(frames)} scans have no point labels (first: '
                f'{missing[0]}.label); the generator needs labelled scans')
        poses_file = layout.poses_path(data_root, self.sequence)
        poses = read_poses(poses_file)
        if len(poses) < self.num_scans:
            raise SSCDataError(
                f'{poses_file}: {len(poses)} poses for {self.num_scans} '
                'scans; every scan needs its pose (one line of 12 numbers)')
        calib_file = layout.calib_path(data_root, self.sequence)
        calib = read_calib(calib_file)
        if 'Tr' not in calib:
            raise SSCDataError(
                f'{calib_file}: no Tr (velodyne -> camera) matrix; the '
                'camera poses cannot be moved into the velodyne frame '
                f'(keys found: {sorted(calib) or "none"})')
        tr = calib['Tr'].astype(np.float32)
        tr_inv = _inv_f32(tr)
        # velodyne-frame poses, float32 as the official (Tr^-1 . P . Tr)
        self.poses = np.stack([
            _mat_mul_f32(_mat_mul_f32(tr_inv, p.astype(np.float32)), tr)
            for p in poses[:self.num_scans]
        ])
        self._cache: 'OrderedDict[int, Tuple[np.ndarray, np.ndarray, bool]]'
        self._cache = OrderedDict()
        self.cache_size = int(cache_size or rules.window + 2)

    def scan(self, index: int) -> Tuple[np.ndarray, np.ndarray, bool]:
        """Scan ``index`` after the per-scan filters.

        Returns:
            tuple: ``(xyz (M, 3) float32, labels (M,) uint16,
            any_labelled)`` -- the last from the unfiltered labels (the
            official "is anything labelled" test).
        """
        hit = self._cache.get(index)
        if hit is not None:
            self._cache.move_to_end(index)
            return hit
        scan_file = layout.scan_path(self.data_root, self.sequence, index)
        label_file = layout.point_label_path(self.data_root, self.sequence,
                                             index)
        points = read_scan(scan_file)
        labels = read_point_labels(label_file, num_points=len(points))
        xyz = points[:, :3]
        x, y, z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
        rng = np.sqrt(x * x + y * y + z * z)
        keep = (rng >= np.float32(self.rules.min_range)) & (
            rng <= np.float32(self.rules.max_range))
        if self.rules.hide_car:
            keep &= ~((x < 3.0) & (x > -2.0) & (np.abs(y) < 2.0))
        keep &= self.rules.label_filter(labels)
        entry = (np.ascontiguousarray(xyz[keep]), labels[keep],
                 bool((labels > 0).any()))
        self._cache[index] = entry
        if len(self._cache) > self.cache_size:
            self._cache.popitem(last=False)
        return entry

    def relative_pose(self, anchor: int, index: int) -> np.ndarray:
        """Pose of scan ``index`` in frame ``anchor``'s velodyne frame:
        ``P_anchor^-1 . P_index`` in float32, for the anchor itself too (as
        the official tool computes it: not exactly the identity)."""
        return _mat_mul_f32(_inv_f32(self.poses[anchor]), self.poses[index])

    def window(self, frame: int) -> List[int]:
        """Later scans of ``frame``'s target, the official way: t+1 ..
        t+window clamped at the end -- and the last frame's own scan when
        nothing follows it."""
        n = self.num_scans
        return list(
            range(
                min(n - 1, frame + 1), min(n, frame + self.rules.window + 1)))


def _voxel_indices(xyz: np.ndarray, grid: VoxelGrid) -> np.ndarray:
    """Flat C-order index of the points inside ``grid`` (float32 floor, as
    the official insert), others dropped."""
    off = np.asarray(grid.min_bound, dtype=np.float32)
    ijk = np.floor((xyz - off) / np.float32(grid.voxel_size)).astype(np.int64)
    dims = np.asarray(grid.dims)
    inside = ((ijk >= 0) & (ijk < dims)).all(axis=1)
    ijk = ijk[inside]
    return (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2], inside


def voxelize_frame(
        sequence: ScanSequence,
        frame: int,
        grid: VoxelGrid = SEMANTIC_KITTI_GRID) -> Optional[SSCFrame]:
    """The four grids of ``frame`` (v1.1 layout), or None when the window
    has no labelled point (the official tool skips such frames).

    Args:
        sequence: The frame's sequence.
        frame: Frame index (0 .. num_scans - 1).
        grid: Target geometry (its ``z_offset`` must be 0: layouts are
            applied when writing).
    """
    if grid.z_offset:
        raise ValueError('voxelize_frame builds the v1.1 grid; pass '
                         "layout='v1.0' when writing instead of a z_offset")
    n_vox = int(np.prod(grid.dims))
    t0 = time.perf_counter()
    later = sequence.window(frame)
    if not any(sequence.scan(s)[2] for s in later):
        return None
    own_xyz, own_lab, _ = sequence.scan(frame)
    own_idx, inside = _voxel_indices(
        _transform_f32(sequence.relative_pose(frame, frame), own_xyz), grid)
    own_lab = own_lab[inside]
    vidx, labs, sensors = [own_idx], [own_lab], []
    for s in later:
        xyz, lab, _ = sequence.scan(s)
        ap = sequence.relative_pose(frame, s)
        idx, inside = _voxel_indices(_transform_f32(ap, xyz), grid)
        vidx.append(idx)
        labs.append(lab[inside])
        sensors.append(ap[:3, 3])
    vidx = np.concatenate(vidx)
    labs = np.concatenate(labs)
    t1 = time.perf_counter()
    own_voted, _ = vote_labels(own_idx, own_lab, n_vox)
    label, occupied = vote_labels(vidx, labs, n_vox)
    t2 = time.perf_counter()
    args = (grid.dims, grid.min_bound, grid.voxel_size)
    occlusion = occlusion_grid(occupied, *args)
    t3 = time.perf_counter()
    invalid = invalid_grid(occupied, occlusion, np.asarray(sensors), *args)
    t4 = time.perf_counter()
    shape = tuple(grid.dims)
    return SSCFrame(
        bin=(own_voted > 0).reshape(shape),
        label=label.reshape(shape),
        occluded=(occlusion > -1).reshape(shape),
        invalid=invalid.reshape(shape),
        scans=[frame] + later,
        timings=dict(
            accumulate=t1 - t0,
            vote=t2 - t1,
            occlusion=t3 - t2,
            invalid=t4 - t3))


def frame_is_complete(out_root: str,
                      sequence,
                      frame,
                      grid: VoxelGrid = SEMANTIC_KITTI_GRID) -> bool:
    """All four ``voxels/`` files of the frame exist with their sizes."""
    n_vox = int(np.prod(grid.dims))
    sizes = dict(
        bin=n_vox // 8,
        label=n_vox * 2,
        invalid=n_vox // 8,
        occluded=n_vox // 8)
    for kind, size in sizes.items():
        path = layout.voxel_path(out_root, sequence, frame, kind)
        if not osp.isfile(path) or osp.getsize(path) != size:
            return False
    return True


def _existing(out_root: str, sequence, frame) -> List[str]:
    return [
        kind for kind in layout.VOXEL_KINDS
        if osp.exists(layout.voxel_path(out_root, sequence, frame, kind))
    ]


def _link_inputs(data_root: str, out_root: str, seq: str) -> None:
    src = osp.abspath(layout.sequence_dir(data_root, seq))
    dst = layout.sequence_dir(out_root, seq)
    os.makedirs(dst, exist_ok=True)
    for name in ('velodyne', 'labels', 'poses.txt', 'calib.txt', 'times.txt'):
        target, link = osp.join(src, name), osp.join(dst, name)
        if osp.exists(target) and not osp.lexists(link):
            os.symlink(target, link)


def write_frame(result: SSCFrame,
                out_root: str,
                sequence,
                frame,
                layout_name: str = 'v1.1') -> None:
    """Write the four files atomically (``.bin`` last: a frame with a
    ``.bin`` was written whole unless the process died between renames)."""
    files = result.files(layout_name)
    for kind in ('label', 'invalid', 'occluded', 'bin'):
        path = layout.voxel_path(out_root, sequence, frame, kind)
        if kind == 'label':
            write_voxel_labels(path, files[kind])
        else:
            write_voxel_mask(path, files[kind])


# --------------------------------------------------------------------------- #
# the tool
_WORKER_STATE: Dict[str, object] = {}


def _work(task) -> Tuple[str, int, str, Dict[str, float]]:
    """Build and write one frame in a worker (its sequence cached per
    process, so a worker's consecutive frames share scans)."""
    seq, frame = task
    cfg = _WORKER_STATE['cfg']
    sequences = _WORKER_STATE.setdefault('sequences', {})
    if seq not in sequences:
        sequences.clear()
        sequences[seq] = ScanSequence(cfg['data_root'], seq, cfg['rules'])
    t0 = time.perf_counter()
    result = voxelize_frame(sequences[seq], frame, cfg['grid'])
    if result is None:
        return seq, frame, 'skipped (no labelled point in its window)', {}
    write_frame(result, cfg['out_root'], seq, frame, cfg['layout'])
    timings = dict(result.timings, total=time.perf_counter() - t0)
    return seq, frame, 'written', timings


def make_ssc_labels(data_root: str,
                    sequences: Iterable,
                    out_root: Optional[str] = None,
                    rules: VoxelizerRules = VoxelizerRules(),
                    layout_name: str = 'v1.1',
                    frames: Optional[Sequence[int]] = None,
                    workers: int = 1,
                    overwrite: bool = False,
                    grid: VoxelGrid = SEMANTIC_KITTI_GRID,
                    progress: bool = True,
                    link_inputs: bool = False) -> Dict[str, object]:
    """Write ``OUT_ROOT/sequences/XX/voxels/NNNNNN.{bin,label,invalid,
    occluded}`` for the selected frames of ``sequences``.

    Frames whose four files exist are skipped (a rerun resumes); a frame with
    only some of them (a release that lacks ``.label``, a run killed between
    two renames) is refused unless ``overwrite``, since mixing our files with
    other ones would give an inconsistent frame -- except while another run
    writes the same tree (its :class:`~sscp_plugin.fileio.WriterLock`
    ``OUT_ROOT/.make_ssc_labels.lock`` is held): its frames in progress are
    computed here too (the same bytes, written atomically).

    Args:
        data_root: The folder that holds ``sequences/``.
        sequences: Sequence ids.
        out_root: Where ``sequences/XX/voxels/`` go (``data_root`` if None).
        rules: Window, stride, filters.
        layout_name: ``'v1.1'`` or ``'v1.0'`` (:data:`LAYOUTS`).
        frames: Only these frame indices (default: the stride's frames).
        workers: Processes (fork); 1 = this process.
        overwrite: Rewrite frames whose files exist.
        grid: Target geometry (SemanticKITTI's).
        progress: Show a progress bar.
        link_inputs: Symlink each sequence's inputs (``velodyne/``,
            ``labels/``, ``poses.txt``, ``calib.txt``, ``times.txt``) into
            ``out_root`` so it is a complete, trainable tree (an existing
            entry is left alone).

    Returns:
        dict: ``written``, ``skipped_existing``, ``skipped_unlabelled``
        (lists of ``'XX/NNNNNN'``) and ``timings`` (per-step seconds of
        every written frame).

    Raises:
        SSCDataError: a bad sequence (missing / gapped scans, missing
            labels, short poses, calib without ``Tr``, count mismatch of a
            scan and its labels), or partial frames without ``overwrite``.
    """
    if layout_name not in LAYOUTS:
        raise ValueError(f'layout must be one of {LAYOUTS}, got '
                         f'{layout_name!r}')
    out_root = data_root if out_root is None else out_root
    # shared while writing; exclusive on entry = no other run writes here,
    # so a partial frame is a killed run's (refused), not a live one's
    with WriterLock(out_root, GENERATOR_LOCK) as lock:
        tasks, skipped, partial, partial_tasks = [], [], [], []
        for seq in sequences:
            seq_obj = ScanSequence(data_root, seq, rules, cache_size=1)
            wanted = (
                select_frames(seq_obj.num_scans, rules.stride)
                if frames is None else list(frames))
            for f in wanted:
                if not 0 <= int(f) < seq_obj.num_scans:
                    raise SSCDataError(
                        f'{layout.sequence_dir(data_root, seq)}: frame {f} '
                        f'is outside the {seq_obj.num_scans} scans of the '
                        'sequence')
                name = f'{seq_obj.sequence}/{layout.frame_id(f)}'
                if not overwrite and frame_is_complete(
                        out_root, seq_obj.sequence, f, grid):
                    skipped.append(name)
                    continue
                have = _existing(out_root, seq_obj.sequence, f)
                if have and not overwrite:
                    partial.append(f'{name} (has {", ".join(have)})')
                    partial_tasks.append((seq_obj.sequence, int(f)))
                    continue
                tasks.append((seq_obj.sequence, int(f)))
        if partial and not lock.exclusive:
            # another run writes this tree now: its frames in progress look
            # partial; computing them too writes the same bytes, atomically
            tasks.extend(partial_tasks)
            partial = []
        if partial:
            raise SSCDataError(
                f'{osp.join(out_root, "sequences")}: {len(partial)} frame(s) '
                f'have only some voxels/ files, e.g. {partial[0]}: a release '
                'without .label or a run killed mid-frame. Pass --overwrite '
                'to rewrite them (and every selected frame), or --out for a '
                'new tree')
        lock.share()  # from here on other runs may write beside this one
        if link_inputs and osp.abspath(out_root) != osp.abspath(data_root):
            for seq in sequences:
                _link_inputs(data_root, out_root, layout.sequence_id(seq))
        summary = dict(
            written=[],
            skipped_existing=skipped,
            skipped_unlabelled=[],
            timings=[])
        cfg = dict(
            data_root=data_root,
            out_root=out_root,
            rules=rules,
            grid=grid,
            layout=layout_name)
        bar = None
        if progress and tasks:
            from mmengine.utils import ProgressBar
            bar = ProgressBar(len(tasks))

        def collect(res):
            seq, frame, status, timings = res
            name = f'{seq}/{layout.frame_id(frame)}'
            if status == 'written':
                summary['written'].append(name)
                summary['timings'].append(timings)
            else:
                summary['skipped_unlabelled'].append(name)
            if bar is not None:
                bar.update()

        _WORKER_STATE.clear()
        _WORKER_STATE['cfg'] = cfg
        try:
            if workers <= 1 or len(tasks) <= 1:
                for task in tasks:
                    collect(_work(task))
            else:
                import multiprocessing as mp
                ctx = mp.get_context('fork')
                # contiguous chunks: a worker's frames share most scans
                chunk = max(1, len(tasks) // (workers * 4))
                with ctx.Pool(workers) as pool:
                    for res in pool.imap(_work, tasks, chunksize=chunk):
                        collect(res)
        finally:
            _WORKER_STATE.clear()
        if bar is not None:
            bar.file.write('\n')
        return summary
