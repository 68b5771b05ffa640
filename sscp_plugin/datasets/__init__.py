"""Datasets and transforms."""
from .semantickitti_ssc import SPLITS, SemanticKittiSSCDataset, list_frames
from .transforms import *  # noqa: F401,F403

__all__ = ['SemanticKittiSSCDataset', 'SPLITS', 'list_frames']
