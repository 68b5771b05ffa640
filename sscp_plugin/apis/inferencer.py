"""``SSCInferencer``: a trained SSC model on any lidar scan, no dataset tree.

mmengine's :class:`~mmengine.infer.BaseInferencer` shape (mmdet3d's
``LidarSeg3DInferencer``): a config and a checkpoint in, called on a file,
folder, glob, array or list; the config's test pipeline with its loaders
swapped for scan files (docs/inference.md).
"""
import copy
import os.path as osp
import time
from collections import defaultdict
from typing import Any, Dict, List, Optional, Sequence, Union

import numpy as np
import torch
from mmengine.config import Config
from mmengine.dataset import pseudo_collate
from mmengine.infer import BaseInferencer
from mmengine.logging import print_log
from mmengine.runner.checkpoint import (_load_checkpoint,
                                        _load_checkpoint_to_model)

from ..core.grid import SEMANTIC_KITTI_GRID, detect_z_offset
from ..core.label_map import SEMANTIC_KITTI
from ..datasets.prior_stage import dataset_pipeline
from ..engine.checkpoint_layouts import (adapt_checkpoint,
                                         check_release_priors,
                                         check_state_dict_fits,
                                         pipeline_priors)
from ..fileio import SSCDataError, layout, read_scan, read_voxel_mask
from ..fileio.point_clouds import scan_extension
from ..registry import MODELS, TRANSFORMS, build_in_scope
from ..utils.checkpoint import CheckpointLoadError
from .inputs import ScanInput, label_candidates, list_scans, tree_frame

__all__ = ['SSCInferencer', 'sensor_height_transform', 'load_ssc_checkpoint']

#: Height of SemanticKITTI's velodyne above the road (m): the grid's frame.
KITTI_SENSOR_HEIGHT = 1.73
#: Timing stages of :attr:`SSCInferencer.timings`.
STAGES = ('read', 'segment', 'priors', 'forward', 'write')
_READ_STEPS = ('LoadPointCloud', 'LoadSSCTarget', 'LoadPseudoLabels')
_GT_MODES = ('oracle', 'denoised')


def _type_name(step: Any) -> str:
    name = step['type'] if isinstance(step, dict) else type(step).__name__
    return str(name).split('.')[-1]


def sensor_height_transform(height: float) -> np.ndarray:
    """4x4 sensor -> grid transform of a level sensor ``height`` m above
    the ground (SemanticKITTI's sits at 1.73 m: points move by
    ``height - 1.73`` m up, the ray origin with them)."""
    mat = np.eye(4)
    mat[2, 3] = float(height) - KITTI_SENSOR_HEIGHT
    return mat


def load_ssc_checkpoint(model: torch.nn.Module,
                        filename: str,
                        cfg: Optional[Any] = None) -> dict:
    """Load ``filename`` into ``model`` strictly, by its content, as
    :class:`~sscp_plugin.engine.SSCRunner` does for ``sscp-test``.

    A released SSC-Priors file is converted and its priors checked against
    ``cfg``'s test pipeline.

    Raises:
        CheckpointLoadError: unreadable file; (a
            :class:`CheckpointMismatchError`) weights that do not fit.
    """
    try:
        checkpoint = _load_checkpoint(filename, map_location='cpu')
    except FileNotFoundError as e:
        raise CheckpointLoadError(str(e)) from e
    checkpoint, release = adapt_checkpoint(checkpoint, model, filename, True)
    if release is not None and cfg is not None:
        priors = pipeline_priors(cfg, 'test')
        if priors is not None:
            check_release_priors(release['semantics'], release['visibility'],
                                 priors, filename)
    check_state_dict_fits(model, checkpoint['state_dict'], filename)
    _load_checkpoint_to_model(model, checkpoint, strict=True)
    return checkpoint


class _SegmentorLabels:
    """Per-point labels made in line by a WaffleIron segmentor (replaces
    ``LoadPseudoLabels`` when the inferencer is given one)."""

    def __init__(self, segmentor, num_votes: int, seed: int,
                 probs: bool) -> None:
        self.segmentor, self.num_votes = segmentor, int(num_votes)
        self.seed, self.probs = int(seed), bool(probs)

    def __call__(self, results: dict) -> dict:
        from ..models.waffleiron.tta import tta_predict
        points = results['points']
        if points.shape[1] < 4:
            raise SSCDataError(f'{results.get("lidar_path")}: the segmentor '
                               'reads intensity; the scan has none')
        try:
            vote = tta_predict(
                self.segmentor,
                np.ascontiguousarray(points[:, :4], np.float32),
                num_votes=self.num_votes,
                seed=self.seed if self.num_votes > 1 else None)
        except ValueError as e:
            raise SSCDataError(f'{results.get("lidar_path")}: the segmentor '
                               f'cannot take the scan ({e})') from e
        results['pts_semantic_mask'] = vote.labels.astype(np.int64)
        if self.probs:
            results['pts_semantic_prob'] = (vote.scores /
                                            vote.num_votes).astype(np.float32)
        return results


class SSCInferencer(BaseInferencer):
    """Complete the scene of lidar scans with a trained SSC model.

    Args:
        model: Config file, :class:`~mmengine.config.Config` or dict; any of
            the four backbones.
        weights: Checkpoint: this plugin's, or a released SSC-Priors ``.pt``
            (converted; its priors checked against the config). None = random
            weights (smoke tests only; warned).
        device: ``'cpu'``, ``'cuda'``, ...; None = mmengine's choice.
        labels: Per-point label files for a semantic prior: a file, a folder
            (``DIR/<stem>.label``, ``.npy``, ``.npz``) or a pattern with
            ``{stem}``; None = next to each scan (a scan in a SemanticKITTI
            tree: its ``labels/`` for the oracle configs).
        segmentor: ``(config, checkpoint)`` of a ``WaffleIronSegmentor``
            that labels each scan in line instead (``checkpoint`` None =
            random weights, smoke tests only).
        tta: Segmentor votes (1 = no test-time augmentation).
        intensity: ``'require'`` or ``'zero'``: feed 0 to a model that reads
            the points' intensity (SSA-SC, JS3C-Net, a segmentor) when a scan
            has none; the others never read it (their priors do not).
        sensor_to_grid: 4x4 sensor -> velodyne-frame transform; default
            identity (SemanticKITTI's velodyne frame).
        sensor_height: Alternative to ``sensor_to_grid``: the sensor's
            height above the ground (m).
        z_offset: Voxel layer shift; None = the config's test dataset
            (``'auto'`` detects it for scans in a tree with voxels, else 0).
        amp: CUDA autocast for the forward.
        scope: Registry scope.
    """

    def __init__(self,
                 model: Union[str, Config, dict],
                 weights: Optional[str] = None,
                 device: Optional[str] = None,
                 labels: Optional[str] = None,
                 segmentor: Optional[Sequence[Optional[str]]] = None,
                 tta: int = 1,
                 intensity: str = 'require',
                 sensor_to_grid: Optional[np.ndarray] = None,
                 sensor_height: Optional[float] = None,
                 z_offset: Optional[Union[int, str]] = None,
                 amp: bool = False,
                 scope: str = 'sscp') -> None:
        if sensor_to_grid is not None and sensor_height is not None:
            raise ValueError('give sensor_to_grid or sensor_height, not both')
        if sensor_height is not None:
            sensor_to_grid = sensor_height_transform(sensor_height)
        self.sensor_to_grid = None if sensor_to_grid is None else \
            np.asarray(sensor_to_grid, np.float64)
        self.labels = labels
        self.intensity = intensity
        self.amp = bool(amp)
        self.tta = int(tta)
        self._segmentor_spec = segmentor
        self._z_offset_arg = z_offset
        self._z_cache: Dict[str, int] = {}
        self.timings: Dict[str, List[float]] = defaultdict(list)
        import sscp_plugin  # noqa: F401  (registers every module)
        super().__init__(model, weights, device, scope, show_progress=True)

    # ------------------------------------------------------------ model #
    def _init_model(self, cfg, weights, device='cpu'):
        if 'model' not in cfg:
            raise ValueError('SSCInferencer: the config has no `model`')
        model = build_in_scope(MODELS, copy.deepcopy(cfg.model))
        model.cfg = cfg
        if weights is None:
            print_log(
                'SSCInferencer: no checkpoint, random weights: the '
                'predictions are meaningless (smoke tests only)',
                logger='current',
                level=30)
        else:
            load_ssc_checkpoint(model, str(weights), cfg)
        self.device = torch.device(device)
        return model.to(self.device).eval()

    def _init_collate(self, cfg):
        name = (cfg.get('test_dataloader') or {}).get('collate_fn')
        if name is None:
            return pseudo_collate  # what the test Runner uses
        return super()._init_collate(cfg)

    def _init_visualizer(self, cfg):
        return None  # the writers of .outputs draw (PNG, PLY, HTML)

    # --------------------------------------------------------- pipeline #
    def _init_pipeline(self, cfg) -> List[Any]:
        loader = cfg.get('test_dataloader')
        dataset = loader.get('dataset') if loader else None
        if dataset and dataset.get('prior') is not None:
            # the scan's own priors: a priors cache holds a dataset tree's
            dataset = dict(dataset, prior=dict(dataset['prior'], cache=None))
        steps = dataset_pipeline(dataset) if dataset else None
        if not steps:
            steps = cfg.get('test_pipeline')
        if not steps:
            raise ValueError('SSCInferencer: the config has no test pipeline '
                             '(test_dataloader.dataset.pipeline)')
        z = self._z_offset_arg
        if z is None:
            z = dataset.get('z_offset', 0) if dataset else 0
        self.z_offset = z
        origin = (0.0, 0.0, 0.0) if self.sensor_to_grid is None else tuple(
            float(v) for v in self.sensor_to_grid[:3, 3])
        self.needs_gt = False
        self.label_source = None
        self._segments = self._segmentor_spec is not None
        segmentor = None
        if self._segmentor_spec is not None:
            segmentor = self._build_segmentor(*self._segmentor_spec)
        # intensity matters only to a model that reads the points (SSA-SC,
        # JS3C-Net) and to the segmentor; the priors never read it
        packs = [s for s in steps if _type_name(s) == 'PackSSCInputs']
        reads_points = segmentor is not None or any(
            'points' in tuple(s.get('keys', ('prior', ))) for s in packs)
        self.reads_intensity = reads_points
        out = []
        for step in steps:
            step = dict(step)
            name = _type_name(step)
            if name in ('LoadLidarScan', 'LoadPointCloud'):
                step = dict(
                    type='LoadPointCloud',
                    use_dim=step.get('use_dim', 4),
                    nonfinite=step.get('nonfinite', 'warn'),
                    empty=step.get('empty', 'raise'),
                    intensity=self.intensity if reads_points else 'zero',
                    sensor_to_grid=self.sensor_to_grid)
            elif name == 'LoadSSCTarget':
                step['allow_missing'] = True
            elif name == 'LoadPseudoLabels':
                self.label_source = step.get('source', 'label')
                if segmentor is not None:
                    out.append(
                        (name,
                         _SegmentorLabels(segmentor, self.tta, 0,
                                          self.label_source == 'probs')))
                    continue
            elif name in ('RaycastVisibility', 'BuildPriorTensor'):
                if name == 'RaycastVisibility' and step.get(
                        'mode', 'ours') in _GT_MODES:
                    self.needs_gt = True
                if any(origin):
                    step['origin'] = origin
            elif name in ('LoadVoxelOccupancy', 'CachedPriors',
                          'CacheInMemory'):
                raise ValueError(
                    f'SSCInferencer: the test pipeline has {name}, which '
                    'reads a dataset tree; the inferencer builds the priors '
                    'from the scan (use a config whose test pipeline runs '
                    'LoadPseudoLabels / RaycastVisibility / BuildPriorTensor)')
            out.append((_type_name(step), build_in_scope(TRANSFORMS, step)))
        if segmentor is not None and self.label_source is None:
            raise ValueError('SSCInferencer: a segmentor was given, but the '
                             "config's test pipeline has no semantic prior "
                             '(no LoadPseudoLabels)')
        return out

    def _build_segmentor(self, config: str, checkpoint: Optional[str]):
        from ..models.waffleiron import (WaffleIronSegmentor,
                                         load_segmentor_checkpoint)
        cfg = config if isinstance(config, Config) else Config.fromfile(config)
        seg = build_in_scope(MODELS, cfg.model)
        if not isinstance(seg, WaffleIronSegmentor):
            raise ValueError(f'{config}: model type {cfg.model.get("type")!r}'
                             ' is not WaffleIronSegmentor')
        if checkpoint is None:
            print_log(
                'SSCInferencer: segmentor without checkpoint, random '
                'weights: the semantic prior is meaningless',
                logger='current',
                level=30)
        else:
            load_segmentor_checkpoint(seg, checkpoint)
        return seg.to(self.device).fold_norms().eval()

    # ------------------------------------------------------------ infos #
    def _frame_z_offset(self, tree) -> int:
        if self.z_offset != 'auto':
            return int(self.z_offset)
        if tree is None:
            return 0
        root, seq, frame = tree
        if seq not in self._z_cache:
            vox = layout.voxel_path(root, seq, frame, 'bin')
            z = 0
            if osp.isfile(vox):
                ious = detect_z_offset(
                    read_scan(layout.scan_path(root, seq, frame)),
                    read_voxel_mask(vox), SEMANTIC_KITTI_GRID)
                z = max(ious, key=ious.get)
            self._z_cache[seq] = z
        return self._z_cache[seq]

    def scan_info(self, scan: ScanInput, index: int = 0) -> dict:
        """The data info the pipeline reads for ``scan``."""
        if scan.path is not None:  # the scan's own faults come first
            scan_extension(scan.path)
            if '://' not in scan.path and not osp.isfile(scan.path):
                raise SSCDataError(f'{scan.path}: file not found')
        tree = tree_frame(scan.path)
        info = dict(
            token=scan.name,
            sample_idx=index,
            lidar_path=scan.path,
            label_map=SEMANTIC_KITTI,
            z_offset=self._frame_z_offset(tree))
        if scan.points is not None:
            info['points'] = scan.points
        if tree is not None:
            root, seq, frame = tree
            info.update(sequence=seq, frame_id=frame, token=f'{seq}/{frame}')

            def existing(path):
                return path if osp.isfile(path) else None

            label = existing(layout.voxel_path(root, seq, frame, 'label'))
            invalid = existing(layout.voxel_path(root, seq, frame, 'invalid'))
            if label and invalid:
                info.update(voxel_label_path=label, voxel_invalid_path=invalid)
            info['pts_semantic_mask_path'] = existing(
                layout.frame_path(root, seq, frame, 'labels'))
        if self.label_source is not None:
            exts = {
                'gt': ('.label', ),
                'label': ('.label', ),
                'npy': ('.npy', ),
                'probs': ('.npy', '.npz')
            }[self.label_source]
            key = 'pts_semantic_mask_path' if self.label_source == 'gt' \
                else 'pseudo_label_path'
            if self.labels is not None or key == 'pseudo_label_path' or \
                    info.get(key) is None:
                candidates = label_candidates(self.labels, scan, exts)
                found = next((c for c in candidates if osp.isfile(c)), None)
                if found is None and not self._segments:
                    looked = ', '.join(candidates[:2]) or 'nothing (an array)'
                    raise SSCDataError(
                        f'{scan.source}: no per-point labels for the '
                        f'semantic prior (LoadPseudoLabels source='
                        f'{self.label_source!r}); looked for {looked}; pass '
                        'labels=FILE|DIR|PATTERN (--labels) or a segmentor '
                        '(--segmentor CKPT)')
                info[key] = found
        return info

    # --------------------------------------------------------- one scan #
    def preprocess(self, inputs, batch_size: int = 1, **kwargs):
        """Yield ``(collated batch, [prepared results])`` of one scan each
        (batch size 1, as ``tools/test.py`` runs)."""
        for i, scan in enumerate(list_scans(inputs)):
            results = self.prepare(scan, i)
            yield pseudo_collate([results['packed']]), [results]

    def prepare(self, scan: ScanInput, index: int = 0) -> dict:
        """Run the pipeline on one scan, timed per stage.

        Returns:
            dict with ``packed`` (the pipeline's output) and ``points``,
            ``prior``, ``gt_ssc``, ``num_points_outside_grid``,
            ``num_states`` of the frame.
        """
        results = self.scan_info(scan, index)
        if self.needs_gt and not results.get('voxel_label_path'):
            raise SSCDataError(
                f'{scan.source}: the config builds a ground-truth oracle '
                'visibility prior (mode oracle/denoised), which needs the '
                "frame's voxel labels; use a config without oracle priors "
                'for scans without ground truth')
        keep = {}
        for name, step in self.pipeline:
            t0 = time.perf_counter()
            if name == 'PackSSCInputs':
                keep = {
                    k: results.get(k)
                    for k in ('points', 'prior', 'gt_ssc',
                              'num_points_outside_grid', 'num_states')
                }
            results = step(results)
            if results is None:
                raise SSCDataError(f'{scan.source}: {name} dropped the scan')
            stage = 'segment' if isinstance(step, _SegmentorLabels) else (
                'read' if name in _READ_STEPS else 'priors')
            self._tick(stage, t0)
        keep['packed'] = results
        return keep

    def _tick(self, stage: str, t0: float) -> None:
        dt = time.perf_counter() - t0
        self.timings.setdefault(stage, [0.0])
        self.timings[stage][-1] += dt

    def forward(self, inputs, **kwargs) -> list:
        """``model.test_step`` of a collated batch (no grad, AMP if set)."""
        t0 = time.perf_counter()
        with torch.no_grad():
            if self.amp and self.device.type == 'cuda':
                with torch.autocast('cuda'):
                    out = self.model.test_step(inputs)
            else:
                out = self.model.test_step(inputs)
        if self.device.type == 'cuda':
            torch.cuda.synchronize()
        self._tick('forward', t0)
        return out

    def probabilities(self, inputs) -> np.ndarray:
        """float16 class probabilities ``[C, X, Y, Z]`` of one collated
        scan (a second forward, in ``mode='tensor'``)."""
        t0 = time.perf_counter()
        with torch.no_grad():
            data = self.model.data_preprocessor(inputs, False)
            logits = self.model(**data, mode='tensor')
            probs = torch.softmax(logits.float(), dim=1)[0]
        self._tick('forward', t0)
        return probs.to(torch.float16).cpu().numpy()

    def visualize(self, inputs, preds, **kwargs):
        """Pictures are written by :mod:`.outputs`; nothing here."""
        return None

    def postprocess(self,
                    preds,
                    visualization=None,
                    return_datasample=False,
                    **kwargs):
        """``pred_ssc`` uint8 ``[X, Y, Z]`` train ids per scan."""
        if return_datasample:
            return preds
        return [p.pred_ssc.cpu().numpy().astype(np.uint8) for p in preds]

    def __call__(self, inputs, return_datasamples: bool = False, **kwargs):
        """Predictions of every scan (list of uint8 ``[X, Y, Z]`` train-id
        grids, or data samples). Raises on the first bad scan; the command
        line (:func:`sscp_plugin.apis.infer_scans`) goes on instead."""
        out = []
        for data, _ in self.preprocess(inputs):
            out.extend(
                self.postprocess(self.forward(data), None, return_datasamples))
        return out

    def new_scan(self) -> None:
        """Start a timing row (one per scan)."""
        for stage in STAGES:
            self.timings.setdefault(stage, []).append(0.0)

    @property
    def num_states(self) -> int:
        return int(getattr(self.model, 'num_states', 0))
