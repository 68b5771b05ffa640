"""Datasets and transforms."""
from .class_counts import count_ssc_classes  # noqa: F401
from .semantickitti_points import SemanticKittiPointDataset
from .semantickitti_ssc import SPLITS, SemanticKittiSSCDataset, list_frames
from .transforms import *  # noqa: F401,F403

__all__ = [
    'SemanticKittiSSCDataset', 'SemanticKittiPointDataset', 'SPLITS',
    'list_frames'
]
