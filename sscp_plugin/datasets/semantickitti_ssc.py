"""SemanticKITTI semantic scene completion dataset (official tree layout).

:class:`SemanticKittiSSCDataset` reads the frames of
``DATA_ROOT/sequences/XX/`` (``velodyne/``, ``labels/``, ``voxels/``,
``calib.txt``, ``poses.txt``) and, optionally, the pseudo-labels of
``PSEUDO_LABEL_ROOT/sequences/XX/predictions/``. Paths, ids and the official
``SPLITS`` are :mod:`sscp_plugin.fileio.layout`'s (``SPLITS`` and
``list_frames`` are re-exported here). See docs/semantickitti.md.
"""
import logging
import multiprocessing
import os.path as osp
from typing import Callable, List, Optional, Sequence, Union

from mmengine.dataset import BaseDataset
from mmengine.logging import print_log

from ..core.grid import SEMANTIC_KITTI_GRID, detect_z_offset
from ..core.label_map import SEMANTIC_KITTI, LabelMap
from ..fileio import (SSCDataError, layout, read_poses, read_scan,
                      read_voxel_mask)
from ..fileio.layout import PREDICTION_PATTERN, SPLITS, list_frames
from ..registry import DATASETS, TRANSFORMS, build_in_scope
from .prior_stage import flip_transforms, prior_transforms, reads_pseudo_labels
from .transforms.memory_cache import CacheInMemory

__all__ = ['SemanticKittiSSCDataset', 'SPLITS', 'list_frames']


def _shared_counter():
    # a lock-protected int in shared memory: forked workers add to it
    return multiprocessing.get_context('fork').Value('i', 0)


_KITTI = '/path/to/semantickitti/dataset'
DEMO_HINT = ('Point `data_root` at a SemanticKITTI tree. Configs set it per '
             'dataloader, so override each one that runs (tools/train.py: '
             'train + val; tools/test.py: test), e.g. --cfg-options '
             f'train_dataloader.dataset.data_root={_KITTI} '
             f'val_dataloader.dataset.data_root={_KITTI} '
             f'test_dataloader.dataset.data_root={_KITTI} '
             '(a top-level data_root=... does not reach them; semantic-prior '
             'configs also read <split>_dataloader.dataset.pseudo_label_root)'
             '. Or use the built-in demo data: a configs/demo/*.py config '
             '(generates data/sscp_demo when missing), or '
             '`python tools/make_demo_data.py data/sscp_demo` and '
             'data_root=data/sscp_demo.')


@DATASETS.register_module()
class SemanticKittiSSCDataset(BaseDataset):
    """SemanticKITTI-format SSC dataset.

    Frames are those with a ``voxels/NNNNNN.bin`` file (every 5th scan in the
    official release). Each data info carries every path a transform may
    need; paths of files that do not exist are ``None`` (the test split has
    no labels).

    Args:
        data_root: Root holding ``sequences/``.
        split: ``'train'`` (00-07, 09, 10), ``'val'`` (08), ``'test'``
            (11-21) or ``'trainval'``. Ignored when ``sequences`` is given.
        sequences: Explicit sequence ids (``['00', '08']`` or ints).
        z_offset: Voxel layer shift of the data: 0 (v1.1), 1 (old v1.0) or
            ``'auto'`` to detect it from the first frame with a scan and a
            ``voxels/*.bin`` (see ``tools/check_dataset.py``).
        pseudo_label_root: Root of per-point segmentor predictions.
        pseudo_label_pattern: Path of a frame's predictions relative to
            ``pseudo_label_root``, formatted with ``seq`` and ``frame``.
        label_config: Optional ``semantic-kitti.yaml``-format file for data
            with other label maps; SemanticKITTI's maps by default.
        max_frames: Keep only the first N frames (quick experiments).
        skip_bad_frames: Training only: a frame whose files fail to load
            (any :class:`~sscp_plugin.fileio.SSCDataError`: truncated or
            corrupt scan, labels, voxels, pseudo-labels) is skipped with a
            warning naming the file, and another frame is drawn in its
            place (mmengine's refetch); :class:`~sscp_plugin.engine.
            SkippedFramesHook` logs the count at the end of each epoch.
            Default False: the error stops the run. Validation and test
            (``test_mode``) always raise: every frame must be scored.
        memory_cache: ``dict(until=TYPE, **kwargs)`` keeps the outputs of
            the pipeline's transforms before the first one of type ``TYPE``
            (e.g. ``'RandomFlipSSC'``) in memory, one entry per frame
            (:class:`~sscp_plugin.datasets.transforms.CacheInMemory` with
            ``kwargs``); for small datasets trained over many epochs. The
            random transforms from ``TYPE`` on still draw every time, so the
            training is the same as without the cache. A pipeline without
            ``TYPE`` (a tool's own) is left as it is, with a warning unless
            it is empty. Default None.
        pipeline: Transforms.
        test_mode: mmengine test mode flag.
        **kwargs: Passed to :class:`mmengine.dataset.BaseDataset`.

    Examples:
        >>> ds = SemanticKittiSSCDataset(
        ...     data_root='data/sscp_demo', split='val')  # doctest: +SKIP
        >>> info = ds.get_data_info(0)  # doctest: +SKIP
        >>> info['lidar_path']  # doctest: +SKIP
        'data/sscp_demo/sequences/08/velodyne/000000.bin'
    """

    METAINFO = SEMANTIC_KITTI.metainfo()

    def __init__(self,
                 data_root: str = '',
                 split: str = 'train',
                 sequences: Optional[Sequence[Union[str, int]]] = None,
                 z_offset: Union[int, str] = 0,
                 pseudo_label_root: Optional[str] = None,
                 pseudo_label_pattern: str = PREDICTION_PATTERN,
                 label_config: Optional[str] = None,
                 max_frames: Optional[int] = None,
                 skip_bad_frames: bool = False,
                 memory_cache: Optional[dict] = None,
                 pipeline: Sequence[Union[dict, Callable]] = (),
                 prior: Optional[dict] = None,
                 post_pipeline: Sequence[Union[dict, Callable]] = (),
                 test_mode: bool = False,
                 **kwargs) -> None:
        if sequences is None:
            if split not in SPLITS:
                raise ValueError(f'unknown split {split!r}; choose one of '
                                 f'{sorted(SPLITS)} or pass `sequences`')
            sequences = SPLITS[split]
        self.split = split
        self.sequences = [layout.sequence_id(s) for s in sequences]
        if not (z_offset == 'auto' or z_offset in (0, 1, -1)):
            raise ValueError(
                f"z_offset must be 0, 1 or 'auto', got {z_offset!r}")
        self.z_offset = z_offset
        if not reads_pseudo_labels(prior):
            pseudo_label_root = None  # the stage reads no segmentor files
        self.pseudo_label_root = pseudo_label_root
        self.pseudo_label_pattern = pseudo_label_pattern
        self.max_frames = max_frames
        self.skip_bad_frames = bool(skip_bad_frames)
        # shared with forked data-loader workers, read by SkippedFramesHook
        self.skipped_frames = _shared_counter()
        self.label_map: LabelMap = (
            LabelMap.from_yaml(label_config)
            if label_config else SEMANTIC_KITTI)
        metainfo = kwargs.pop('metainfo', None) or self.label_map.metainfo()
        # Build through our registry so the dataset works without a default
        # scope too (other scopes stay reachable as 'mmcv.X', 'mmdet3d.X').
        head, tail = list(pipeline), list(post_pipeline)
        if prior is not None:
            head += prior_transforms(prior)
            tail = flip_transforms(prior) + tail
        head, tail = _build(head), _build(tail)
        if memory_cache is not None:
            head = _cache_head(head, dict(memory_cache))
        pipeline = head + tail
        super().__init__(
            ann_file='',
            data_root=data_root,
            metainfo=metainfo,
            pipeline=pipeline,
            test_mode=test_mode,
            **kwargs)

    # ------------------------------------------------------------------ #
    def load_data_list(self) -> List[dict]:
        """Scan the tree and build one data info per frame with voxel files."""
        root = self.data_root
        seq_root = layout.sequences_root(root)
        if not osp.isdir(seq_root):
            raise FileNotFoundError(
                f'SemanticKittiSSCDataset: {seq_root!r} does not exist. ' +
                DEMO_HINT)
        data_list: List[dict] = []
        missing_seqs = []
        for seq in self.sequences:
            frames = layout.list_sequence_frames(root, seq, 'bin')
            if not frames:
                missing_seqs.append(seq)
                continue
            data_list.extend(self._sequence_infos(seq, frames))
        if missing_seqs:
            print_log(
                f'sequences without voxels/*.bin under {seq_root}: '
                f'{missing_seqs}',
                logger='current',
                level=30)
        if not data_list:
            raise FileNotFoundError(
                f'SemanticKittiSSCDataset: no frame with voxels/*.bin in '
                f'sequences {self.sequences} under {seq_root}. ' + DEMO_HINT)
        if self.max_frames is not None:
            data_list = data_list[:int(self.max_frames)]
        z_offset = (
            self._detect_z_offset(data_list)
            if self.z_offset == 'auto' else int(self.z_offset))
        for i, info in enumerate(data_list):
            info['sample_idx'] = i
            info['z_offset'] = z_offset
        return data_list

    def _sequence_infos(self, seq: str, frames: List[str]) -> List[dict]:
        root = self.data_root
        # one listing per kind instead of a stat per frame and file
        present = {
            kind: set(layout.list_sequence_frames(root, seq, kind))
            for kind in ('velodyne', 'labels', 'label', 'invalid', 'occluded')
        }
        poses_path = layout.poses_path(root, seq)
        poses = read_poses(poses_path) if osp.isfile(poses_path) else None
        calib_path = layout.calib_path(root, seq)
        infos = []
        for frame in frames:

            def path(kind):
                return (layout.frame_path(root, seq, frame, kind)
                        if frame in present[kind] else None)

            pseudo = None
            if self.pseudo_label_root:
                pseudo = osp.join(
                    self.pseudo_label_root,
                    self.pseudo_label_pattern.format(seq=seq, frame=frame))
            pose = None
            if poses is not None and int(frame) < len(poses):
                pose = poses[int(frame)]
            infos.append(
                dict(
                    sequence=seq,
                    frame_id=frame,
                    token=f'{seq}/{frame}',
                    lidar_path=path('velodyne'),
                    pts_semantic_mask_path=path('labels'),
                    pseudo_label_path=pseudo,
                    voxel_bin_path=layout.voxel_path(root, seq, frame, 'bin'),
                    voxel_label_path=path('label'),
                    voxel_invalid_path=path('invalid'),
                    voxel_occluded_path=path('occluded'),
                    calib_path=calib_path if osp.isfile(calib_path) else None,
                    poses_path=poses_path if poses is not None else None,
                    pose=pose,
                ))
        return infos

    def prepare_data(self, idx: int):
        """The pipeline on frame ``idx``; None (refetch) for a bad frame
        when ``skip_bad_frames`` is on in training."""
        if not self.skip_bad_frames or self.test_mode:
            return super().prepare_data(idx)
        try:
            return super().prepare_data(idx)
        except SSCDataError as e:
            if self.skipped_frames is None:  # unpickled copy (spawn)
                self.skipped_frames = _shared_counter()
            with self.skipped_frames.get_lock():
                self.skipped_frames.value += 1
                n = self.skipped_frames.value
            token = self.get_data_info(idx).get('token', idx)
            print_log(
                f'skip_bad_frames: frame {token} skipped ({e}); another '
                f'frame is drawn instead ({n} skipped this epoch so far)',
                logger='current',
                level=logging.WARNING)
            return None

    def __getstate__(self) -> dict:
        # shared memory travels to forked workers only; a pickled copy
        # (spawn workers, deepcopy) starts its own count
        state = self.__dict__.copy()
        state['skipped_frames'] = None
        return state

    def _detect_z_offset(self, data_list: List[dict]) -> int:
        for info in data_list:
            if info['lidar_path'] is None:
                continue
            ious = detect_z_offset(
                read_scan(info['lidar_path']),
                read_voxel_mask(info['voxel_bin_path']), SEMANTIC_KITTI_GRID)
            best = max(ious, key=ious.get)
            print_log(
                f'z_offset=auto: {info["token"]} IoU per offset '
                f'{ {k: round(v, 3) for k, v in ious.items()} } -> '
                f'{best}',
                logger='current')
            return best
        raise SSCDataError("z_offset='auto' needs at least one frame with "
                           'both velodyne/*.bin and voxels/*.bin under '
                           f'{self.data_root}')

    def get_data_info(self, idx: int) -> dict:
        """Data info of frame ``idx`` (a copy; includes ``label_map``)."""
        info = super().get_data_info(idx)
        info['label_map'] = self.label_map
        return info


def _build(steps: list) -> list:
    return [
        build_in_scope(TRANSFORMS, t) if isinstance(t, dict) else t
        for t in steps
    ]


def _cache_head(head: list, cfg: dict) -> list:
    """``head`` (the loading steps and the prior stage) wrapped in a
    :class:`~sscp_plugin.datasets.transforms.CacheInMemory`."""
    if 'until' in cfg:
        raise ValueError(
            'memory_cache: `until` is gone; the cache keeps `pipeline` and '
            'the prior stage, so move the steps to run every time into '
            '`post_pipeline` and drop `until`')
    if not head:
        # a tool building the dataset with its own pipeline (class counts,
        # precompute_priors) has nothing to cache: slower, never wrong
        return head
    return [CacheInMemory(transforms=head, **cfg)]
