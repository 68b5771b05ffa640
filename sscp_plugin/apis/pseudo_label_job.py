"""WaffleIron pseudo-labels of a SemanticKITTI tree: the offline job.

:func:`make_pseudo_labels` (behind ``tools/make_pseudo_labels.py``) runs
:func:`~sscp_plugin.models.waffleiron.tta.tta_predict` on every selected
scan and writes ``predictions/NNNNNN.label`` (uint32 raw ids) and optionally
``probs/NNNNNN.npy`` (the summed softmax) atomically, so a killed run
resumes by skipping the finished frames; a manifest (:data:`MANIFEST_FILE`)
keeps a rerun with other settings from mixing files, and :func:`frame_seed`
makes a frame's votes independent of order, resume point and process count.
See docs/pseudo_labels.md#waffleiron-pseudo-labels-inside-the-plugin.
"""
import json
import logging
import os
import os.path as osp
import re
import sys
import time
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np
from mmengine.logging import print_log

from ..core.label_map import SEMANTIC_KITTI, LabelMap
from ..fileio import (SSCDataError, atomic_save_npy, atomic_write_bytes,
                      file_sha256, layout, read_scan, write_point_labels)
from ..fileio.locks import WriterLock
from ..fileio.semantickitti import check_file_size
from ..models.waffleiron.tta import VoteResult, tta_predict

__all__ = [
    'MANIFEST_FILE', 'frame_seed', 'list_scan_frames',
    'frame_outputs_complete', 'predict_scan_file', 'write_frame_outputs',
    'remove_stale_temps', 'OutputLock', 'check_manifest', 'write_manifest',
    'PseudoLabelSummary', 'make_pseudo_labels', 'run_pseudo_label_job'
]

#: Settings of the run that wrote a prediction root, at its top level.
MANIFEST_FILE = 'make_pseudo_labels.json'

Frame = Tuple[str, str]  # (sequence, frame) ids


def frame_seed(seed: int, seq: str, frame: str) -> int:
    """Seed of one frame's votes, from the run's seed and the frame ids.

    Args:
        seed: Run seed.
        seq: Sequence id.
        frame: Frame id.

    Returns:
        A 63-bit int (``numpy`` ``SeedSequence`` of the three numbers).
    """
    words = np.random.SeedSequence([int(seed), int(seq),
                                    int(frame)]).generate_state(2, np.uint32)
    return (int(words[0]) << 31) ^ int(words[1])


def list_scan_frames(data_root: str,
                     sequences: Sequence[str],
                     frames: str = 'all',
                     max_frames: Optional[int] = None) -> List[Frame]:
    """Scans to label, in sequence then frame order.

    Args:
        data_root: Root holding ``sequences/XX/velodyne/``.
        sequences: Sequence ids.
        frames: ``'all'`` (every scan) or ``'ssc'`` (only the scans with a
            ``voxels/NNNNNN.bin``: every 5th, the frames whose
            pseudo-labels feed the SSC prior).
        max_frames: Keep the first N (quick runs).

    Returns:
        ``[(seq, frame), ...]``.

    Raises:
        SSCDataError: no scan at all in the selection.
    """
    if frames not in ('all', 'ssc'):
        raise ValueError(f"frames must be 'all' or 'ssc', got {frames!r}")
    out: List[Frame] = []
    without = []
    for seq in sequences:
        seq = layout.sequence_id(seq)
        stems = layout.list_sequence_frames(data_root, seq, 'velodyne')
        if frames == 'ssc':
            voxels = set(layout.list_sequence_frames(data_root, seq, 'bin'))
            stems = [s for s in stems if s in voxels]
        out.extend((seq, s) for s in stems)
        if not stems:
            without.append(seq)
    if out and without:
        print_log(
            f'sequences without scans under {data_root} (skipped): '
            f'{without}',
            logger='current',
            level=logging.WARNING)
    if not out:
        what = 'velodyne/*.bin with a voxels/*.bin' if frames == 'ssc' \
            else 'velodyne/*.bin'
        raise SSCDataError(f'{data_root}: no scan ({what}) in sequences '
                           f'{[layout.sequence_id(s) for s in sequences]}')
    return out[:max_frames] if max_frames is not None else out


def _probs_path(out_root: str, seq: str, frame: str) -> str:
    return layout.frame_path(out_root, seq, frame, 'probs')


def frame_outputs_complete(out_root: str,
                           seq: str,
                           frame: str,
                           num_points: int,
                           probs: bool = False,
                           num_classes: int = 19) -> bool:
    """Whether a frame's outputs exist and fit its scan.

    Files are written atomically, so an existing file is whole; this also
    checks that it belongs to a scan of ``num_points`` points (a file of
    another scan or another writer is not taken as done).

    Args:
        out_root: Prediction root.
        seq: Sequence id.
        frame: Frame id.
        num_points: Points of the scan.
        probs: Require the scores file too.
        num_classes: Columns of the scores.

    Returns:
        True when every required file is there and fits.
    """
    label = layout.prediction_path(out_root, seq, frame)
    try:
        check_file_size(label, 'point_labels', num_points=num_points)
    except SSCDataError:
        return False
    if not probs:
        return True
    try:
        arr = np.load(_probs_path(out_root, seq, frame), mmap_mode='r')
    except (OSError, ValueError):
        return False
    return arr.shape == (num_points, num_classes) and arr.dtype == np.float32


def predict_scan_file(model, scan_path: str, **kwargs) -> VoteResult:
    """:func:`tta_predict` of one scan file.

    Args:
        model: The segmentor (norms folded).
        scan_path: ``velodyne/*.bin`` file.
        **kwargs: Passed to :func:`tta_predict`.

    Returns:
        The scan's :class:`VoteResult`.

    Raises:
        SSCDataError: unreadable scan, or one the preprocessing cannot take
            (too few points); the message names the file.
    """
    scan = read_scan(scan_path)
    try:
        return tta_predict(model, scan, **kwargs)
    except ValueError as e:
        raise SSCDataError(f'{scan_path}: {e}') from e


def write_frame_outputs(out_root: str,
                        seq: str,
                        frame: str,
                        result: VoteResult,
                        probs: bool = False) -> None:
    """Write a frame's ``.label`` (and scores) atomically.

    The scores go first: the label file, which marks a frame as labelled
    for the readers, is written last.
    """
    if probs:
        atomic_save_npy(
            _probs_path(out_root, seq, frame),
            result.scores.astype(np.float32, copy=False))
    write_point_labels(
        layout.prediction_path(out_root, seq, frame), result.raw_labels)


# a temp file of atomic_write_bytes for one of our outputs:
# .NNNNNN.label.<8 hex>.tmp / .NNNNNN.npy.<8 hex>.tmp
_OUR_TEMP = re.compile(r'^\.\d{6}\.(?:label|npy)\.[0-9a-f]{8}\.tmp$')


class OutputLock(WriterLock):
    """The :class:`~sscp_plugin.fileio.WriterLock` of a prediction root.

    Every writer holds it shared while it writes; a process removes temp
    files (:func:`remove_stale_temps`) only while it holds it exclusively,
    i.e. when no other writer is active: a temp file then belongs to a
    killed run, never to a live one.

    Usage::

        with OutputLock(out_root) as lock:
            if lock.exclusive:       # nobody else is writing here
                remove_stale_temps(out_root, sequences)
            lock.share()             # now write, beside other writers
    """

    def __init__(self, out_root: str) -> None:
        super().__init__(out_root, '.make_pseudo_labels.lock')


def remove_stale_temps(out_root: str, sequences: Sequence[str]) -> int:
    """Remove the temp files a killed run left in the output folders.

    Only names of :func:`~sscp_plugin.fileio.atomic_write_bytes` temp files
    for our outputs (``.NNNNNN.label.<8 hex>.tmp``, ``.NNNNNN.npy.<8
    hex>.tmp``) are touched. Call it before any process of a run writes,
    holding an :class:`OutputLock` exclusively (no other writer active).

    Args:
        out_root: Prediction root.
        sequences: Sequence ids whose folders to clean.

    Returns:
        The number of files removed.
    """
    removed = 0
    for seq in sequences:
        for kind in ('predictions', 'probs'):
            folder = osp.join(
                layout.sequence_dir(out_root, seq),
                layout.FRAME_FILES[kind][0])
            if not osp.isdir(folder):
                continue
            for name in os.listdir(folder):
                if _OUR_TEMP.match(name):
                    try:
                        os.unlink(osp.join(folder, name))
                        removed += 1
                    except FileNotFoundError:
                        pass
    return removed


def check_manifest(out_root: str, settings: Dict[str, Any]) -> None:
    """Refuse to add outputs to a root written with other settings.

    Args:
        out_root: Prediction root.
        settings: The settings that decide the outputs (JSON types).

    Raises:
        SSCDataError: the root's manifest records other values (the message
            names them).
    """
    path = osp.join(out_root, MANIFEST_FILE)
    if not osp.isfile(path):
        return
    settings = json.loads(json.dumps(settings))  # tuples -> lists, as read
    try:
        with open(path, encoding='utf-8') as f:
            old = json.load(f).get('settings', {})
    except (OSError, ValueError) as e:
        raise SSCDataError(f'{path}: unreadable manifest ({e}); remove it '
                           'or use --overwrite') from e
    diff = [
        f'{k}: {old.get(k)!r} -> {settings.get(k)!r}'
        for k in sorted(set(old) | set(settings))
        if old.get(k) != settings.get(k)
    ]
    if diff:
        shown = '; '.join(d[:200] for d in diff[:4])
        raise SSCDataError(
            f'{path}: the predictions under {out_root} were made with other '
            f'settings ({shown}); write to another --out, or pass '
            '--overwrite to recompute the selected frames')


def write_manifest(out_root: str,
                   settings: Dict[str, Any],
                   extra: Optional[Dict[str, Any]] = None) -> None:
    """Record the run's settings (atomic JSON at the root)."""
    body = dict(settings=settings, **(extra or {}))
    atomic_write_bytes(
        osp.join(out_root, MANIFEST_FILE),
        json.dumps(body, indent=2, sort_keys=True).encode())


@dataclass
class PseudoLabelSummary:
    """What :func:`make_pseudo_labels` did on this process.

    Attributes:
        written: Frames computed and written.
        skipped: Frames whose outputs were already complete.
        replaced: Frames that had a ``.label`` which was not complete for
            this run (it did not fit its scan, or the scores were asked for
            and missing) and were recomputed (included in ``written``).
        seconds: Wall time of the frames written (reading, inference and
            writing).
        stale_temps: Temp files of an earlier killed run removed.
    """

    written: List[Frame] = field(default_factory=list)
    skipped: List[Frame] = field(default_factory=list)
    replaced: List[Frame] = field(default_factory=list)
    seconds: float = 0.0
    stale_temps: int = 0


def make_pseudo_labels(
        model,
        data_root: str,
        out_root: str,
        frames: Sequence[Frame],
        num_votes: int = 1,
        seed: int = 0,
        batch_size: int = 1,
        probs: bool = False,
        overwrite: bool = False,
        amp: bool = False,
        label_map: Optional[LabelMap] = None,
        rank: int = 0,
        world_size: int = 1,
        progress: bool = True,
        clean_temps: Optional[bool] = None) -> PseudoLabelSummary:
    """Label this process's share of ``frames`` (``frames[rank::world]``).

    Args:
        model: The segmentor, norms folded, on its device.
        data_root: Root holding ``sequences/XX/velodyne/``.
        out_root: Prediction root to write.
        frames: All frames of the run (:func:`list_scan_frames`).
        num_votes: Votes per scan (1 = no TTA).
        seed: Run seed (see :func:`frame_seed`).
        batch_size: Votes per forward.
        probs: Also write the scores.
        overwrite: Recompute frames whose outputs exist.
        amp: CUDA autocast.
        label_map: Learning id -> raw id map (SemanticKITTI's).
        rank: This process's rank.
        world_size: Number of processes.
        progress: mmengine progress bar on stderr.
        clean_temps: Remove a killed run's temp files first
            (:func:`remove_stale_temps`); None: only in a single-process
            run (with several, rank 0 must do it before the others start).

    Returns:
        :class:`PseudoLabelSummary` of this process.

    Raises:
        SSCDataError: a scan cannot be read or processed (file named).
    """
    label_map = label_map or SEMANTIC_KITTI
    mine = list(frames)[rank::world_size]
    summary = PseudoLabelSummary()
    if clean_temps is None:
        clean_temps = world_size == 1
    with OutputLock(out_root) as lock:
        if clean_temps and lock.exclusive:
            sequences = sorted(set(seq for seq, _ in frames))
            summary.stale_temps = remove_stale_temps(out_root, sequences)
        lock.share()  # writers of the same root run side by side
        _label_frames(model, data_root, out_root, mine, summary, num_votes,
                      seed, batch_size, probs, overwrite, amp, label_map,
                      progress)
    return summary


def _label_frames(model, data_root, out_root, mine, summary, num_votes, seed,
                  batch_size, probs, overwrite, amp, label_map,
                  progress) -> None:
    bar = None
    if progress and mine:
        from mmengine.utils import ProgressBar
        bar = ProgressBar(len(mine), file=sys.stderr)
    for seq, frame in mine:
        scan_path = layout.scan_path(data_root, seq, frame)
        if not overwrite:
            n = check_file_size(scan_path, 'scan') // 16
            if frame_outputs_complete(out_root, seq, frame, n, probs,
                                      model.num_classes):
                summary.skipped.append((seq, frame))
                if bar is not None:
                    bar.update()
                continue
            if osp.exists(layout.prediction_path(out_root, seq, frame)):
                summary.replaced.append((seq, frame))
        t0 = time.perf_counter()
        result = predict_scan_file(
            model,
            scan_path,
            num_votes=num_votes,
            seed=frame_seed(seed, seq, frame) if num_votes > 1 else None,
            batch_size=batch_size,
            amp=amp,
            label_map=label_map)
        write_frame_outputs(out_root, seq, frame, result, probs)
        summary.seconds += time.perf_counter() - t0
        summary.written.append((seq, frame))
        if bar is not None:
            bar.update()
    if bar is not None:
        sys.stderr.write('\n')


def _init_dist(launcher: str, device: str) -> Tuple[int, int, bool]:
    """``(rank, world_size, owned)``: the process group of ``launcher=
    'pytorch'`` (gloo on CPU, nccl on CUDA; ``owned``: created here)."""
    import torch
    from mmengine.dist import get_dist_info
    if launcher == 'none':
        return 0, 1, False
    if launcher != 'pytorch':
        raise ValueError(f"launcher {launcher!r}: use 'none' or 'pytorch'")
    import torch.distributed as dist
    missing = [
        k for k in ('RANK', 'WORLD_SIZE', 'MASTER_ADDR', 'MASTER_PORT')
        if k not in os.environ
    ]
    if missing:
        raise ValueError(f'--launcher pytorch needs the torchrun environment; '
                         f'{missing} are not set (start it with torchrun)')
    owned = not dist.is_initialized()
    if owned:
        if device == 'cuda':
            # mmengine's init_dist always sets a CUDA device, so CPU runs
            # (gloo) set the group up here; CUDA runs do the same with nccl
            torch.cuda.set_device(int(os.environ.get('LOCAL_RANK', 0)))
        dist.init_process_group(backend='nccl' if device == 'cuda' else 'gloo')
    rank, world = get_dist_info()
    return rank, world, owned


def run_pseudo_label_job(config: str,
                         checkpoint: str,
                         data_root: str,
                         sequences: Sequence[str],
                         out_root: str,
                         *,
                         frames: str = 'all',
                         max_frames: Optional[int] = None,
                         num_votes: int = 1,
                         batch_size: int = 1,
                         seed: int = 0,
                         probs: bool = False,
                         overwrite: bool = False,
                         device: str = 'cpu',
                         amp: bool = False,
                         launcher: str = 'none',
                         trust_checkpoint: bool = False,
                         cfg_options: Optional[dict] = None,
                         evaluate: bool = True,
                         progress: bool = True) -> int:
    """``tools/make_pseudo_labels.py``'s whole job; returns the exit status.

    Builds the config's ``WaffleIronSegmentor`` (``checkpoint='none'``:
    seeded random weights, smoke tests only), refuses a prediction root
    written with other settings (the manifest), labels ``frames`` of
    ``sequences`` (:func:`make_pseudo_labels`, split over the ranks of
    ``launcher='pytorch'``), prints the summary and, with ``evaluate``, the
    point mIoU of the frames with GT labels.

    Raises:
        SSCDataError, FileNotFoundError, ValueError: bad input (one line).
    """
    import torch
    from mmengine.config import Config
    if device == 'cuda' and not torch.cuda.is_available():
        raise ValueError('--device cuda, but CUDA is not available')
    cfg = Config.fromfile(config)
    if cfg_options:
        cfg.merge_from_dict(cfg_options)
    if 'model' not in cfg:
        raise SSCDataError(f'{config}: the config has no `model`')
    sequences = [layout.sequence_id(s) for s in sequences]
    rank, world, owned = _init_dist(launcher, device)
    try:
        return _run_job(cfg, config, checkpoint, data_root, sequences, frames,
                        max_frames, num_votes, batch_size, seed, out_root,
                        probs, overwrite, device, amp, trust_checkpoint,
                        evaluate, progress, rank, world)
    finally:
        if owned:
            import torch.distributed as dist
            dist.destroy_process_group()


def _run_job(cfg, config, checkpoint, data_root, sequences, frames, max_frames,
             num_votes, batch_size, seed, out_root, probs, overwrite, device,
             amp, trust_checkpoint, evaluate, progress, rank, world) -> int:
    """:func:`run_pseudo_label_job` once the process group (if any) is up."""
    import torch
    from mmengine.dist import all_reduce, barrier

    from ..evaluation.point_metric import evaluate_point_predictions
    from ..models.waffleiron import (WaffleIronSegmentor,
                                     load_segmentor_checkpoint)
    from ..registry import MODELS, build_in_scope
    from ..utils.config import to_plain

    prog = 'make_pseudo_labels'
    model_cfg = to_plain(cfg.model)
    selected = list_scan_frames(data_root, sequences, frames, max_frames)
    # the model: the same weights on every rank (random init is seeded)
    torch.manual_seed(seed)
    model = build_in_scope(MODELS, model_cfg)
    if not isinstance(model, WaffleIronSegmentor):
        raise SSCDataError(f'{config}: model type {model_cfg.get("type")!r} '
                           'is not WaffleIronSegmentor')
    random_init = checkpoint.lower() == 'none'
    if random_init:
        layout_name, digest = 'random init', None
        if rank == 0:
            print(
                f'{prog}: --checkpoint none: random weights (PyTorch '
                f'default init, seed {seed}); for smoke tests only, '
                'the labels are meaningless',
                file=sys.stderr)
    else:
        layout_name = load_segmentor_checkpoint(model, checkpoint,
                                                trust_checkpoint)
        digest = file_sha256(checkpoint)
    dev = torch.device('cpu')
    if device == 'cuda':
        dev = torch.device('cuda', torch.cuda.current_device())
    model.to(dev).fold_norms()  # as the official evaluation does

    # what decides the outputs; a rerun with other values is refused
    tta = num_votes > 1
    settings = json.loads(
        json.dumps(
            dict(
                model=model_cfg,
                checkpoint_sha256=digest,
                random_init_seed=seed if random_init else None,
                num_votes=num_votes,
                seed=seed if tta else None,
                batch_size=batch_size if tta else None,
                amp=amp)))
    if not overwrite:
        check_manifest(out_root, settings)
    barrier()
    if rank == 0:
        write_manifest(
            out_root, settings,
            dict(
                config=osp.abspath(config),
                checkpoint='none' if random_init else osp.abspath(checkpoint),
                checkpoint_layout=layout_name,
                data_root=osp.abspath(data_root),
                torch=torch.__version__,
                device=str(dev)))
        with OutputLock(out_root) as lock:
            # only while no other run writes here: its temps are live
            stale = remove_stale_temps(out_root,
                                       sequences) if lock.exclusive else 0
        if stale:
            print(f'removed {stale} temp file(s) of an interrupted run')
    barrier()
    summary = make_pseudo_labels(
        model,
        data_root,
        out_root,
        selected,
        num_votes=num_votes,
        seed=seed,
        batch_size=batch_size,
        probs=probs,
        overwrite=overwrite,
        amp=amp,
        rank=rank,
        world_size=world,
        progress=progress and rank == 0,
        clean_temps=False)
    mine = (len(summary.written), len(summary.skipped), len(summary.replaced),
            summary.seconds)
    counts = torch.tensor(mine, dtype=torch.float64)
    # sums over the ranks (mmengine moves it to nccl's device and back;
    # no-op without a group)
    all_reduce(counts)
    barrier()
    if rank != 0:
        return 0
    written, skipped, replaced, seconds = counts.tolist()
    speed = f', {seconds / written:.2f} s per scan' if written else ''
    print(f'{prog}: {int(written)} frame(s) written, {int(skipped)} '
          f'complete and skipped, {int(replaced)} incomplete rewritten; '
          f'{len(selected)} frames, votes {num_votes}, checkpoint '
          f'{layout_name}{speed}; outputs under {out_root}')
    if not evaluate:
        return 0
    try:
        res = evaluate_point_predictions(
            data_root,
            out_root,
            sequences,
            frames=frames,
            allow_missing=True,
            progress=False)
    except FileNotFoundError:
        print(f'{prog}: no GT point labels (labels/*.label) with predictions '
              f'in sequences {" ".join(sequences)}: not scored')
        return 0
    print(f'Point-level results of {out_root} (sequences '
          f'{" ".join(res.sequences)}, frames={frames}): '
          f'{res.num_frames} frames with GT labels and predictions')
    print(res.table())
    return 0
