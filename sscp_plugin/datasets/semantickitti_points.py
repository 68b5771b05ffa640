"""SemanticKITTI point segmentation dataset: one sample per lidar scan.

The training data of the semantic prior's segmentor (WaffleIron,
``configs/waffleiron/``): every ``velodyne/NNNNNN.bin`` of the selected
sequences with its ``labels/NNNNNN.label`` (absent on the test split). The
tree layout is :mod:`sscp_plugin.fileio.layout`'s::

    DATA_ROOT/sequences/XX/velodyne/NNNNNN.bin
                          /labels/NNNNNN.label
"""
import os.path as osp
from typing import Callable, List, Optional, Sequence, Union

from mmengine.dataset import BaseDataset
from mmengine.logging import print_log

from ..core.label_map import SEMANTIC_KITTI, LabelMap
from ..fileio import layout
from ..fileio.layout import SPLITS
from ..registry import DATASETS, TRANSFORMS, build_in_scope
from .semantickitti_ssc import DEMO_HINT

__all__ = ['SemanticKittiPointDataset']


@DATASETS.register_module()
class SemanticKittiPointDataset(BaseDataset):
    """SemanticKITTI-format lidar segmentation dataset (scans + labels).

    Args:
        data_root: Root holding ``sequences/``.
        split: ``'train'`` (00-07, 09, 10), ``'val'`` (08), ``'test'``
            (11-21) or ``'trainval'``. Ignored when ``sequences`` is given.
        sequences: Explicit sequence ids (``['00', '08']`` or ints).
        frames: ``'all'`` (every scan, as the official WaffleIron trainer)
            or ``'ssc'`` (only the scans with a ``voxels/NNNNNN.bin``, the
            frames of the SSC benchmark).
        require_labels: Raise when a scan has no ``labels/*.label``
            (training and validation need them; the test split has none).
        label_config: Optional ``semantic-kitti.yaml``-format file for data
            with other label maps; SemanticKITTI's maps by default. Its
            class names are the dataset's ``metainfo``.
        max_frames: Keep only the first N scans (quick experiments).
        pipeline: Transforms.
        test_mode: mmengine test mode flag.
        **kwargs: Passed to :class:`mmengine.dataset.BaseDataset`.

    Each data info has ``sequence``, ``frame_id``, ``token``
    (``'XX/NNNNNN'``), ``lidar_path``, ``pts_semantic_mask_path`` (None
    without labels) and ``sample_idx``.

    Examples:
        >>> ds = SemanticKittiPointDataset(
        ...     data_root='data/sscp_demo', sequences=['08'])  # doctest: +SKIP
        >>> ds.get_data_info(0)['token']  # doctest: +SKIP
        '08/000000'
    """

    FRAMES = ('all', 'ssc')

    def __init__(self,
                 data_root: str = '',
                 split: str = 'train',
                 sequences: Optional[Sequence[Union[str, int]]] = None,
                 frames: str = 'all',
                 require_labels: bool = True,
                 label_config: Optional[str] = None,
                 max_frames: Optional[int] = None,
                 pipeline: Sequence[Union[dict, Callable]] = (),
                 test_mode: bool = False,
                 **kwargs) -> None:
        if sequences is None:
            if split not in SPLITS:
                raise ValueError(f'unknown split {split!r}; choose one of '
                                 f'{sorted(SPLITS)} or pass `sequences`')
            sequences = SPLITS[split]
        if frames not in self.FRAMES:
            raise ValueError(f'frames must be one of {self.FRAMES}, got '
                             f'{frames!r}')
        self.split = split
        self.sequences = [layout.sequence_id(s) for s in sequences]
        self.frames = frames
        self.require_labels = bool(require_labels)
        self.max_frames = max_frames
        self.label_map: LabelMap = (
            LabelMap.from_yaml(label_config)
            if label_config else SEMANTIC_KITTI)
        metainfo = kwargs.pop('metainfo', None) or self.label_map.metainfo()
        pipeline = [
            build_in_scope(TRANSFORMS, t) if isinstance(t, dict) else t
            for t in pipeline
        ]
        super().__init__(
            ann_file='',
            data_root=data_root,
            metainfo=metainfo,
            pipeline=pipeline,
            test_mode=test_mode,
            **kwargs)

    def load_data_list(self) -> List[dict]:
        """List the scans of the selected sequences (sequence, frame order).

        Raises:
            FileNotFoundError: no ``sequences/`` folder, or no scan at all.
            SSCDataError: ``require_labels`` and scans without labels (the
                message names the first few).
        """
        from ..fileio import SSCDataError
        root = self.data_root
        seq_root = layout.sequences_root(root)
        if not osp.isdir(seq_root):
            raise FileNotFoundError(
                f'SemanticKittiPointDataset: {seq_root!r} does not exist. ' +
                DEMO_HINT)
        data_list: List[dict] = []
        without_scans, unlabelled = [], []
        for seq in self.sequences:
            stems = layout.list_sequence_frames(root, seq, 'velodyne')
            if self.frames == 'ssc':
                voxels = set(layout.list_sequence_frames(root, seq, 'bin'))
                stems = [s for s in stems if s in voxels]
            if not stems:
                without_scans.append(seq)
                continue
            labelled = set(layout.list_sequence_frames(root, seq, 'labels'))
            for frame in stems:
                label = (
                    layout.point_label_path(root, seq, frame)
                    if frame in labelled else None)
                if label is None:
                    unlabelled.append(layout.scan_path(root, seq, frame))
                data_list.append(
                    dict(
                        sequence=seq,
                        frame_id=frame,
                        token=f'{seq}/{frame}',
                        lidar_path=layout.scan_path(root, seq, frame),
                        pts_semantic_mask_path=label))
        if without_scans:
            print_log(
                f'sequences without velodyne/*.bin under {seq_root}: '
                f'{without_scans}',
                logger='current',
                level=30)
        if not data_list:
            raise FileNotFoundError(
                'SemanticKittiPointDataset: no scan (velodyne/*.bin'
                f'{" with voxels/*.bin" if self.frames == "ssc" else ""}) in '
                f'sequences {self.sequences} under {seq_root}. ' + DEMO_HINT)
        if unlabelled and self.require_labels:
            raise SSCDataError(
                f'SemanticKittiPointDataset: {len(unlabelled)} scans have no '
                f'labels/*.label (e.g. {unlabelled[:3]}); training and '
                'validation need them -- set require_labels=False for '
                'unlabelled data (the test split)')
        if self.max_frames is not None:
            data_list = data_list[:int(self.max_frames)]
        for i, info in enumerate(data_list):
            info['sample_idx'] = i
        return data_list
