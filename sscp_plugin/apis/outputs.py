"""What ``sscp-infer`` writes per scan, every file atomically.

``NAME.label`` (uint16 raw ids, SemanticKITTI), ``NAME.npz`` (``pred`` train
ids, ``prior``, ``gt`` when known, optional float16 ``probs``), ``NAME.ply``
(occupied voxel centres coloured by class), ``NAME.png`` (scan | prior |
prediction | GT) and an HTML viewer per scan or per folder (docs/inference.md).
"""
import io
import os.path as osp
from typing import Dict, List, Optional, Sequence

import numpy as np

from ..core.grid import SEMANTIC_KITTI_GRID
from ..core.label_map import IGNORE_INDEX, SEMANTIC_KITTI
from ..core.prior_states import RELEASE_EMPTY, RELEASE_UNKNOWN, prior_states
from ..fileio import SSCDataError, atomic_write_bytes

__all__ = [
    'OUTPUT_KINDS', 'DEFAULT_OUTPUTS', 'output_paths', 'scan_done',
    'write_scan_outputs', 'write_folder_viewer', 'display_prior'
]

#: Files ``sscp-infer`` can write per scan (``--outputs``).
OUTPUT_KINDS = ('label', 'npz', 'ply', 'png', 'html')
#: Written by default (the per-scan HTML only with ``--viewer scan``).
DEFAULT_OUTPUTS = ('label', 'npz', 'ply', 'png')


def output_paths(out_dir: str, name: str,
                 kinds: Sequence[str]) -> Dict[str, str]:
    """``kind -> out_dir/NAME.<ext>`` for the requested kinds."""
    return {k: osp.join(out_dir, f'{name}.{k}') for k in kinds}


def scan_done(paths: Dict[str, str]) -> bool:
    """Every requested file exists (each is written atomically, so an
    existing file is a complete one)."""
    return all(osp.isfile(p) for p in paths.values())


def display_prior(prior: np.ndarray, coding: str) -> np.ndarray:
    """A prior grid in this plugin's state ids (the release coding's EMPTY
    0 / class c / UNKNOWN 20 become C / c - 1 / C + 1) for the pictures."""
    if coding != 'release':
        return prior
    states = prior_states(True, True)
    out = prior.astype(np.int16) - 1
    out[prior == RELEASE_EMPTY] = states.empty
    out[prior == RELEASE_UNKNOWN] = states.unknown
    return out.astype(np.uint8)


def _npz_bytes(arrays: Dict[str, np.ndarray]) -> bytes:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def _ply(path: str, pred: np.ndarray) -> None:
    from ..visualization import label_colors, write_ply
    idx = np.argwhere((pred > 0) & (pred != IGNORE_INDEX))
    centres = SEMANTIC_KITTI_GRID.voxel_centers(idx)
    write_ply(path, centres, label_colors(pred[tuple(idx.T)]))


def write_scan_outputs(paths: Dict[str, str],
                       frame: dict,
                       coding: str = 'states',
                       header: Optional[str] = None) -> None:
    """Write one scan's files.

    Args:
        paths: :func:`output_paths`.
        frame: ``pred`` (uint8 train ids), ``prior`` (state ids),
            ``num_states``, ``points``, optional ``gt_ssc``, ``probs``.
        coding: The prior's coding (``'states'`` or ``'release'``).
        header: PNG caption (the scan's name).
    """
    from ..evaluation.submission import write_ssc_prediction
    pred = frame['pred']
    gt = frame.get('gt_ssc')
    prior = frame.get('prior')
    if 'npz' in paths:
        arrays = dict(pred=pred)
        if prior is not None:
            arrays.update(
                prior=np.asarray(prior, np.uint8),
                num_states=np.int64(frame.get('num_states') or 0),
                prior_coding=np.array(coding))
        if gt is not None:
            arrays['gt'] = np.asarray(gt, np.uint8)
        if frame.get('probs') is not None:
            arrays['probs'] = frame['probs']
        atomic_write_bytes(paths['npz'], _npz_bytes(arrays))
    if 'ply' in paths:
        _ply(paths['ply'], pred)
    if 'png' in paths:
        from ..visualization import render_ssc
        shown = None if prior is None else display_prior(prior, coding)
        render_ssc(
            paths['png'],
            points=frame.get('points'),
            prior=shown,
            pred=pred,
            gt=gt,
            header=header,
            num_states=None if shown is None else
            (21 if coding == 'release' else frame.get('num_states')))
    if 'html' in paths:
        write_viewer(paths['html'], [frame_layers(frame, coding)], [header])
    if 'label' in paths:  # last: its presence marks a finished scan
        write_ssc_prediction(paths['label'], pred, SEMANTIC_KITTI,
                             SEMANTIC_KITTI_GRID.dims)


def frame_layers(frame: dict, coding: str = 'states') -> dict:
    """Viewer layers (prediction, input prior, ground truth) of a frame."""
    from ..visualization.colors import infer_prior_states
    from ..visualization.html_viewer import label_layer, prior_layer
    gt = frame.get('gt_ssc')
    pred = np.asarray(frame['pred'])
    layers = {'prediction': label_layer(pred)}
    if gt is not None:
        # as the PNG (hide_unscored): voxels the GT never observed (255) are
        # not scored, and models fill them arbitrarily
        layers['prediction, scored voxels'] = label_layer(
            np.where(np.asarray(gt) == IGNORE_INDEX, 0, pred))
    prior = frame.get('prior')
    if prior is not None:
        num = 21 if coding == 'release' else frame.get('num_states')
        layers['input prior'] = prior_layer(
            display_prior(np.asarray(prior), coding),
            infer_prior_states(num, prior=prior))
    if gt is not None:
        layers['ground truth'] = label_layer(gt)
    return layers


def write_viewer(path: str, frames: List[dict],
                 names: Sequence[Optional[str]]) -> str:
    """:func:`~sscp_plugin.visualization.html_viewer.write_html_viewer`."""
    from ..visualization.html_viewer import write_html_viewer
    return write_html_viewer(
        path,
        frames,
        frame_names=[str(n) for n in names],
        title=('sscp-infer: ' + str(names[0])
               if len(names) == 1 else f'sscp-infer: {len(names)} scans'))


def write_folder_viewer(path: str, npz_files: Sequence[str],
                        names: Sequence[str]) -> str:
    """One viewer with a frame slider over the scans' ``.npz`` files.

    Raises:
        SSCDataError: an unreadable ``.npz``.
    """
    frames = []
    for f in npz_files:
        try:
            with np.load(f, allow_pickle=False) as z:
                frame = dict(pred=z['pred'])
                coding = str(z['prior_coding']) if 'prior_coding' in z \
                    else 'states'
                if 'prior' in z:
                    frame.update(
                        prior=z['prior'], num_states=int(z['num_states']))
                if 'gt' in z:
                    frame['gt_ssc'] = z['gt']
        except (OSError, ValueError, KeyError) as e:
            raise SSCDataError(f'{f}: cannot read ({e})') from e
        frames.append(frame_layers(frame, coding))
    return write_viewer(path, frames, names)
