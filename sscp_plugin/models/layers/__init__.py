"""Reusable layers."""
from .fast_conv import PhaseDilatedConv3d, phase_dilated_conv3d

__all__ = ['PhaseDilatedConv3d', 'phase_dilated_conv3d']
