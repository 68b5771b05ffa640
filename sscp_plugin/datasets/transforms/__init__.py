"""Data transforms (registered in ``sscp_plugin.registry.TRANSFORMS``)."""
from .loading import LoadLidarScan, LoadSSCTarget, LoadVoxelOccupancy

__all__ = ['LoadLidarScan', 'LoadSSCTarget', 'LoadVoxelOccupancy']
