"""Data transforms (registered in ``sscp_plugin.registry.TRANSFORMS``)."""
from .augment import RandomFlipSSC
from .cached_priors import CachedPriors
from .crop import RandomCropSSC
from .formatting import PackSSCInputs
from .loading import (LoadLidarScan, LoadPointCloud, LoadSSCTarget,
                      LoadVoxelOccupancy)
from .memory_cache import CacheInMemory
from .multi_frame import RaycastVisibilityMultiFrame
from .point_seg import (LimitNumPoints, LoadPointSegLabels, PackPointSegInputs,
                        PointSegFeatures, PointVoxelDownsample,
                        RandomFlipPoints, RandomRotatePoints,
                        RandomScalePoints)
from .priors import BuildPriorTensor, LoadPseudoLabels, RaycastVisibility

__all__ = [
    'LoadLidarScan', 'LoadPointCloud', 'LoadSSCTarget', 'LoadVoxelOccupancy',
    'LoadPseudoLabels', 'RaycastVisibility', 'BuildPriorTensor',
    'RandomFlipSSC', 'RandomCropSSC', 'PackSSCInputs', 'CachedPriors',
    'CacheInMemory', 'LoadPointSegLabels', 'PointSegFeatures',
    'PointVoxelDownsample', 'LimitNumPoints', 'RandomRotatePoints',
    'RandomFlipPoints', 'RandomScalePoints', 'PackPointSegInputs',
    'RaycastVisibilityMultiFrame'
]
