"""Grid geometry and label maps shared by every other sub-package."""
from .grid import (SEMANTIC_KITTI_GRID, VoxelGrid, detect_z_offset,
                   occupancy_iou)
from .label_map import IGNORE_INDEX, SEMANTIC_KITTI, LabelMap

__all__ = [
    'VoxelGrid', 'SEMANTIC_KITTI_GRID', 'detect_z_offset', 'occupancy_iou',
    'LabelMap', 'SEMANTIC_KITTI', 'IGNORE_INDEX'
]
