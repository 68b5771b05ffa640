"""Write the synthetic demo dataset as a SemanticKITTI-format tree.

:func:`generate_demo_dataset` simulates every frame of each sequence and
writes ``velodyne/``, ``labels/``, ``predictions/`` (the emulated
segmentor), ``voxels/`` and the pose / calibration files, then
``demo_meta.json`` last (the tree is complete when it exists);
:func:`ensure_demo_data` regenerates only when that file or its parameters
differ. The layout and the rule of each voxel file:
docs/demo_recipe.md#the-demo-data.
"""
import json
import os
import os.path as osp
import shutil
import sys
import time
import zlib
from typing import Dict, List, Mapping, Optional

import numpy as np
from mmengine.logging import print_log
from mmengine.utils import ProgressBar

from ..core.grid import SEMANTIC_KITTI_GRID, VoxelGrid
from ..core.label_map import IGNORE_INDEX, SEMANTIC_KITTI
from ..fileio import (atomic_write_bytes, layout, write_point_labels,
                      write_scan, write_voxel_labels, write_voxel_mask)
from .city import THING_RAW_IDS, build_street
from .lidar import cast_rays, hdl64_elevations, ray_directions, remission_model
from .segmentor import (NUM_CLASSES, calibrate_alpha, confusion, draw_segments,
                        miou_from_confusion, predict)

__all__ = [
    'DEMO_VERSION', 'DEFAULT_SEQUENCES', 'META_FILE', 'demo_params',
    'generate_demo_dataset', 'ensure_demo_data', 'read_demo_meta'
]

#: Bump when the generator's output changes for the same parameters.
DEMO_VERSION = '1.0'
#: Default sequences and their number of frames with voxel files.
DEFAULT_SEQUENCES: Dict[str, int] = {'00': 24, '08': 8}
META_FILE = 'demo_meta.json'
_INCOMPLETE = '.sscp_demo_incomplete'

#: Plausible KITTI-like velodyne -> camera-0 transform (x fwd, y left,
#: z up  ->  x right, y down, z fwd) and pinhole projections.
TR_VELO_TO_CAM = np.array([[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, -0.08],
                           [1.0, 0.0, 0.0, -0.27], [0.0, 0.0, 0.0, 1.0]])
_FOCAL, _CX, _CY = 720.0, 610.0, 185.0
_CAM_TX = {'P0': 0.0, 'P1': -0.54, 'P2': 0.06, 'P3': -0.48}


# --------------------------------------------------------------------------- #
def demo_params(*,
                seed: int = 0,
                sequences: Optional[Mapping[str, int]] = None,
                frame_stride: int = 5,
                beams: int = 64,
                azimuth_steps: int = 2048,
                max_range: float = 80.0,
                range_noise: float = 0.02,
                segmentor_miou: float = 0.70,
                write_all_scans: bool = False,
                grid: VoxelGrid = SEMANTIC_KITTI_GRID) -> dict:
    """Validated, JSON-ready generation parameters (the defaults filled in).

    Args: see :func:`generate_demo_dataset`.

    Returns:
        dict: The parameters as stored in ``demo_meta.json``.

    Examples:
        >>> demo_params()['sequences']
        {'00': 24, '08': 8}
    """
    seqs = dict(DEFAULT_SEQUENCES if sequences is None else sequences)
    if not seqs:
        raise ValueError('sequences must name at least one sequence')
    norm = {}
    for k, n in seqs.items():
        try:
            key = layout.sequence_id(k)
        except ValueError as e:
            raise ValueError(f'bad sequence name {k!r}: {e}') from None
        if int(n) != n or n < 1:
            raise ValueError(f'sequence {key}: the number of frames with '
                             f'voxels must be a positive integer, got {n!r}')
        norm[key] = int(n)

    def pos_int(name, val):
        if int(val) != val or val < 1:
            raise ValueError(f'{name} must be a positive integer, got {val!r}')
        return int(val)

    if not 0.0 < segmentor_miou <= 1.0:
        raise ValueError(f'segmentor_miou must be in (0, 1], got '
                         f'{segmentor_miou!r}')
    if not max_range > 0 or not range_noise >= 0:
        raise ValueError(f'max_range must be > 0 and range_noise >= 0, got '
                         f'{max_range!r}, {range_noise!r}')
    if grid.z_offset != 0:
        raise ValueError('the demo writes v1.1-convention voxels; pass a grid '
                         f'with z_offset=0 (got {grid.z_offset})')
    return dict(
        seed=int(seed),
        sequences=norm,
        frame_stride=pos_int('frame_stride', frame_stride),
        beams=pos_int('beams', beams),
        azimuth_steps=pos_int('azimuth_steps', azimuth_steps),
        max_range=float(max_range),
        range_noise=float(range_noise),
        segmentor_miou=float(segmentor_miou),
        write_all_scans=bool(write_all_scans),
        grid=dict(
            min_bound=list(grid.min_bound),
            voxel_size=float(grid.voxel_size),
            dims=list(grid.dims)))


def read_demo_meta(root: str) -> Optional[dict]:
    """Parsed ``demo_meta.json`` of ``root``, or None if absent/unreadable."""
    path = osp.join(root, META_FILE)
    if not osp.isfile(path):
        return None
    try:
        with open(path, encoding='utf-8') as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def _seq_key(seq: str) -> int:
    return zlib.crc32(seq.encode('utf-8'))


def _rng(seed: int, seq: str, *stream: int) -> np.random.Generator:
    return np.random.default_rng(
        np.random.SeedSequence([seed, _seq_key(seq), *stream]))


def _prepare_root(out_root: str, overwrite: bool) -> None:
    meta = osp.join(out_root, META_FILE)
    marker = osp.join(out_root, _INCOMPLETE)
    if osp.isdir(out_root) and os.listdir(out_root):
        ours = osp.exists(meta) or osp.exists(marker)
        if not ours and not overwrite:
            raise FileExistsError(
                f'{out_root} is not empty and holds no {META_FILE} (not a '
                'demo tree); refusing to write into it. Choose an empty or '
                'new directory, or pass overwrite=True to replace its '
                '`sequences/`.')
    os.makedirs(out_root, exist_ok=True)
    if osp.exists(meta):
        os.remove(meta)  # from now on the tree reads as incomplete
    atomic_write_bytes(marker, b'generation in progress\n')
    shutil.rmtree(layout.sequences_root(out_root), ignore_errors=True)


def _mat_line(m: np.ndarray) -> str:
    return ' '.join(f'{v:.12e}' for v in np.asarray(m)[:3, :4].reshape(-1))


def _calib_text() -> str:
    lines = []
    for name, tx in _CAM_TX.items():
        p = np.array(
            [[_FOCAL, 0, _CX, _FOCAL * tx], [0, _FOCAL, _CY, 0], [0, 0, 1, 0]],
            dtype=np.float64)
        lines.append(f'{name}: {_mat_line(p)}')
    lines.append(f'Tr: {_mat_line(TR_VELO_TO_CAM)}')
    return '\n'.join(lines) + '\n'


def _poses_text(velo_xyz: np.ndarray) -> str:
    """KITTI ``poses.txt``: camera-0 poses ``Tr @ T_velo @ inv(Tr)``."""
    inv_tr = np.linalg.inv(TR_VELO_TO_CAM)
    lines = []
    for t in velo_xyz - velo_xyz[0]:
        pose = np.eye(4)
        pose[:3, 3] = t
        cam = TR_VELO_TO_CAM @ pose @ inv_tr
        lines.append(' '.join(f'{v:.6e}' for v in cam[:3, :4].reshape(-1)))
    return '\n'.join(lines) + '\n'


class _Progress:

    def __init__(self, total: int, enabled: bool) -> None:
        self.bar = ProgressBar(total, file=sys.stdout) if enabled else None

    def update(self) -> None:
        if self.bar is not None:
            self.bar.update()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.file.write('\n')
            self.bar.file.flush()


def _hist(counts: np.ndarray,
          names: List[str],
          with_ignore: bool = True) -> Dict[str, int]:
    out = {names[c]: int(counts[c]) for c in range(len(names))}
    if with_ignore:
        out['ignore'] = int(counts[IGNORE_INDEX])
    return out


def _r(x: float) -> float:
    return float(round(float(x), 6))


# --------------------------------------------------------------------------- #
def generate_demo_dataset(out_root: str,
                          *,
                          seed: int = 0,
                          sequences: Optional[Mapping[str, int]] = None,
                          frame_stride: int = 5,
                          beams: int = 64,
                          azimuth_steps: int = 2048,
                          max_range: float = 80.0,
                          range_noise: float = 0.02,
                          segmentor_miou: float = 0.70,
                          write_all_scans: bool = False,
                          grid: VoxelGrid = SEMANTIC_KITTI_GRID,
                          progress: bool = True,
                          overwrite: bool = False) -> dict:
    """Generate the synthetic SemanticKITTI-format demo tree.

    Args:
        out_root: Output root (created; ``sequences/`` is replaced if it is a
            previous demo tree).
        seed: Master seed; the same parameters give byte-identical files.
        sequences: ``{sequence id: number of frames with voxels}``; default
            ``{'00': 24, '08': 8}`` (train 00, val 08).
        frame_stride: Voxel files every that many frames (5 like the
            official release); ``n * frame_stride`` frames are simulated.
        beams: Lidar beams (64 = HDL-64E elevations +2 .. -24.8 deg).
        azimuth_steps: Firings per revolution and beam (2048 = full
            resolution, about 120k returns per scan; lower is faster).
        max_range: Lidar range in metres.
        range_noise: Std of the range noise in metres (kept inside the hit
            voxel).
        segmentor_miou: Target point mIoU of the emulated segmentor.
        write_all_scans: Also write scans/labels/predictions of the frames
            without voxel files.
        grid: SSC grid (``z_offset`` must be 0).
        progress: Show a progress bar.
        overwrite: Allow writing into a non-empty directory that is not a
            demo tree (its ``sequences/`` is deleted).

    Returns:
        dict: Statistics (also stored in ``demo_meta.json``) plus
        ``seconds`` (wall time, not stored, so the meta stays deterministic).

    Raises:
        FileExistsError: ``out_root`` holds other data and not
            ``overwrite``.
        ValueError: Bad parameters.

    Examples:
        >>> stats = generate_demo_dataset(
        ...     '/tmp/tiny_demo', sequences={'00': 1}, frame_stride=1,
        ...     azimuth_steps=64, progress=False)  # doctest: +SKIP
        >>> stats['points_per_scan']['max'] > 0  # doctest: +SKIP
        True
    """
    t_start = time.perf_counter()
    params = demo_params(
        seed=seed,
        sequences=sequences,
        frame_stride=frame_stride,
        beams=beams,
        azimuth_steps=azimuth_steps,
        max_range=max_range,
        range_noise=range_noise,
        segmentor_miou=segmentor_miou,
        write_all_scans=write_all_scans,
        grid=grid)
    out_root = os.fspath(out_root)
    _prepare_root(out_root, overwrite)
    lm = SEMANTIC_KITTI
    names = list(lm.class_names)
    stride = params['frame_stride']
    seqs = params['sequences']
    elev = hdl64_elevations(params['beams'])
    n_rays = elev.size * params['azimuth_steps']
    total = sum(n * stride for n in seqs.values()) + sum(seqs.values())
    bar = _Progress(total, progress)
    print_log(
        f'generating the demo dataset in {out_root}: sequences '
        f'{seqs} (frames with voxels), stride {stride}, '
        f'{elev.size}x{params["azimuth_steps"]} rays per scan',
        logger='current')

    frames: List[dict] = []  # every written scan
    vox_stats: List[dict] = []  # every frame with voxel files
    seq_stats: Dict[str, dict] = {}
    voxel_hist = np.zeros(256, dtype=np.int64)
    point_hist = np.zeros(256, dtype=np.int64)
    for seq, n_vox in seqs.items():
        n_frames = n_vox * stride
        street = build_street(
            _rng(params['seed'], seq, 0),
            grid,
            n_frames,
            max_range=params['max_range'])
        world = street.world
        seen = np.zeros(world.shape, dtype=np.uint8)
        vox_frames = []
        for f in range(n_frames):
            frng = _rng(params['seed'], seq, 1, f)
            dirs = ray_directions(elev, params['azimuth_steps'], frng.random())
            noise = frng.normal(0.0, params['range_noise'], n_rays)
            is_vox = f % stride == 0
            local = np.zeros(grid.dims, dtype=np.uint8) if is_vox else None
            ego = street.ego_cells[f]
            undo = world.stamp_movers(f)
            try:
                res = cast_rays(world, ego, dirs, noise, params['max_range'],
                                seen, local, world.ssc_offset(ego, grid))
                inst = world.instance.reshape(-1)[res['cell']]
            finally:
                world.unstamp(undo)
            fid = layout.frame_id(f)
            if is_vox or params['write_all_scans']:
                raw = res['raw']
                pts = np.empty((raw.size, 4), dtype=np.float32)
                pts[:, :3] = res['points']
                pts[:, 3] = remission_model(raw, res['points'], frng)
                thing = np.isin(raw, list(THING_RAW_IDS))
                write_scan(layout.scan_path(out_root, seq, fid), pts)
                write_point_labels(
                    layout.point_label_path(out_root, seq, fid), raw,
                    np.where(thing, inst, 0))
                gt_train = lm.raw_to_train(raw).astype(np.int64)
                point_hist += np.bincount(gt_train, minlength=256)
                frames.append(
                    dict(
                        seq=seq,
                        fid=fid,
                        n=int(raw.size),
                        draws=draw_segments(gt_train, res['points'], inst,
                                            _rng(params['seed'], seq, 2, f))))
            if is_vox:
                occ = grid.voxelize(pts)
                write_voxel_mask(
                    layout.voxel_path(out_root, seq, fid, 'bin'), occ)
                write_voxel_mask(
                    layout.voxel_path(out_root, seq, fid, 'occluded'),
                    local == 0)
                vox_frames.append(
                    (f, fid, pts, raw, occ, float((local == 0).mean())))
            bar.update()
        # second pass: the sequence's observations are complete now
        for f, fid, pts, raw, occ, occl_frac in vox_frames:
            ego = street.ego_cells[f]
            undo = world.stamp_movers(f)
            try:
                gt_raw = world.crop_labels(ego, grid)
            finally:
                world.unstamp(undo)
            invalid = world.crop_mask(seen, ego, grid) == 0
            overlap = int(np.count_nonzero(occ & invalid))
            if overlap:
                raise RuntimeError(f'{seq}/{fid}: {overlap} voxels are both '
                                   'occupied and invalid (generator bug)')
            write_voxel_labels(
                layout.voxel_path(out_root, seq, fid, 'label'), gt_raw)
            write_voxel_mask(
                layout.voxel_path(out_root, seq, fid, 'invalid'), invalid)
            target = lm.raw_to_ssc(gt_raw)
            valid = ~invalid
            voxel_hist += np.bincount(target[valid], minlength=256)
            idx, keep = grid.points_to_voxels(pts)
            ret_gt = target.reshape(-1)[grid.flat_index(idx[keep])]
            ret_cls = lm.raw_to_ssc(raw[keep])
            vox_stats.append(
                dict(
                    valid_occupied=float(
                        (gt_raw[valid] != 0).mean()) if valid.any() else 0.0,
                    input_occupied=float(occ.mean()),
                    invalid=float(invalid.mean()),
                    occluded=occl_frac,
                    agree=int(np.count_nonzero(ret_gt == ret_cls)),
                    returns_in_grid=int(keep.sum())))
            bar.update()
        velo_xyz = np.stack([world.lattice_point(c) for c in street.ego_cells])
        atomic_write_bytes(
            layout.poses_path(out_root, seq),
            _poses_text(velo_xyz).encode())
        atomic_write_bytes(
            layout.calib_path(out_root, seq),
            _calib_text().encode())
        atomic_write_bytes(
            osp.join(layout.sequence_dir(out_root, seq), 'times.txt'),
            ''.join(f'{0.1 * i:.6e}\n' for i in range(n_frames)).encode())
        seq_stats[seq] = dict(
            frames_with_voxels=n_vox,
            frames_simulated=n_frames,
            layout=street.layout)
        del world, seen, street
    bar.close()

    # ---- emulated segmentor: calibrate one noise scale on every scan ---- #
    draws = [fr['draws'] for fr in frames]
    alpha, miou = calibrate_alpha(draws, params['segmentor_miou'])
    conf_all = np.zeros((NUM_CLASSES, NUM_CLASSES), dtype=np.int64)
    conf_seq = {s: np.zeros_like(conf_all) for s in seqs}
    train_to_raw = lm.train_to_raw_lut.astype(np.uint32)
    for fr in frames:
        pred = predict(fr['draws'], alpha)
        conf = confusion(fr['draws'].gt, pred)
        conf_all += conf
        conf_seq[fr['seq']] += conf
        atomic_write_bytes(
            layout.prediction_path(out_root, fr['seq'], fr['fid']),
            train_to_raw[pred].astype(np.uint32).tobytes())
    miou, iou = miou_from_confusion(conf_all)
    if abs(miou - params['segmentor_miou']) > 0.03:
        print_log(
            f'emulated segmentor mIoU {miou:.3f} is more than 3 points '
            f'from the target {params["segmentor_miou"]:.3f} (too few '
            'points to calibrate?)',
            logger='current',
            level=30)

    # ---- statistics and meta ------------------------------------------- #
    counts = np.array([fr['n'] for fr in frames])
    in_grid = sum(v['returns_in_grid'] for v in vox_stats)
    present = [names[c] for c in range(1, NUM_CLASSES) if voxel_hist[c] > 0]
    stats = dict(
        frames_with_voxels=len(vox_stats),
        scans_written=len(frames),
        points_per_scan=dict(
            mean=_r(counts.mean()),
            min=int(counts.min()),
            max=int(counts.max())),
        valid_voxels_occupied_fraction=_r(
            np.mean([v['valid_occupied'] for v in vox_stats])),
        input_voxels_occupied_fraction=_r(
            np.mean([v['input_occupied'] for v in vox_stats])),
        invalid_fraction=_r(np.mean([v['invalid'] for v in vox_stats])),
        occluded_fraction=_r(np.mean([v['occluded'] for v in vox_stats])),
        return_voxel_agreement=_r(
            sum(v['agree'] for v in vox_stats) / max(in_grid, 1)),
        voxel_class_hist=_hist(voxel_hist, names),
        point_class_hist=_hist(
            point_hist, ['unlabeled'] + names[1:], with_ignore=False),
        gt_classes=present,
        num_gt_classes=len(present),
        segmentor=dict(
            target_miou=params['segmentor_miou'],
            miou=_r(miou),
            alpha=_r(alpha),
            miou_per_sequence={
                s: _r(miou_from_confusion(c)[0])
                for s, c in conf_seq.items()
            },
            class_iou={
                names[c + 1]: (None if np.isnan(iou[c]) else _r(iou[c]))
                for c in range(NUM_CLASSES - 1)
            }),
        sequences=seq_stats)
    meta = dict(
        format='SemanticKITTI',
        generator='sscp_plugin.demo',
        version=DEMO_VERSION,
        z_offset=0,
        params=params,
        stats=stats)
    atomic_write_bytes(
        osp.join(out_root, META_FILE),
        (json.dumps(meta, indent=2, sort_keys=True) + '\n').encode())
    marker = osp.join(out_root, _INCOMPLETE)
    if osp.exists(marker):
        os.remove(marker)
    seconds = time.perf_counter() - t_start
    print_log(
        f'demo dataset ready in {out_root} ({seconds:.1f} s): '
        f'{len(vox_stats)} frames with voxels, '
        f'{stats["points_per_scan"]["mean"]:.0f} points per scan, '
        f'segmentor mIoU {miou:.3f}',
        logger='current')
    return dict(stats, seconds=seconds)


def ensure_demo_data(root: str = 'data/sscp_demo', **kwargs) -> str:
    """Generate the demo tree unless an identical one is already there.

    The tree is regenerated when ``demo_meta.json`` is absent (never
    generated, or interrupted), its version differs, or its parameters
    differ from ``kwargs`` (with the defaults of
    :func:`generate_demo_dataset` filled in); otherwise it returns at once.

    Args:
        root: Demo root.
        **kwargs: Parameters of :func:`generate_demo_dataset` (``progress``
            and ``overwrite`` are passed through and not compared).

    Returns:
        str: ``root``.

    Examples:
        >>> root = ensure_demo_data('data/sscp_demo')  # doctest: +SKIP
    """
    gen_only = {
        k: kwargs.pop(k)
        for k in ('progress', 'overwrite') if k in kwargs
    }
    params = json.loads(json.dumps(demo_params(**kwargs)))
    meta = read_demo_meta(root)
    if meta is None:
        reason = f'no {META_FILE}'
    elif meta.get('version') != DEMO_VERSION:
        reason = (f'generator version {meta.get("version")} != '
                  f'{DEMO_VERSION}')
    elif meta.get('params') != params:
        old = meta.get('params') or {}
        diff = sorted(
            k for k in set(old) | set(params) if old.get(k) != params.get(k))
        reason = f'parameters differ ({", ".join(diff)})'
    else:
        print_log(f'demo data in {root} is up to date', logger='current')
        return root
    print_log(
        f'(re)generating the demo data in {root}: {reason}', logger='current')
    generate_demo_dataset(root, **kwargs, **gen_only)
    return root
