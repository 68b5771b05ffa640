"""Reusable layers."""
from .fast_conv import PhaseDilatedConv3d, phase_dilated_conv3d
from .norm import batch_norm_rows

__all__ = ['PhaseDilatedConv3d', 'phase_dilated_conv3d', 'batch_norm_rows']
