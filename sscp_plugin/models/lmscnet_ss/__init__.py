"""LMSCNet-SS: the BEV 2D U-Net backbone and its prior-aware wrapper."""
from .backbone import LMSCNetSSBackbone, SegmentationHead3D
from .model import LMSCNetSS

__all__ = ['LMSCNetSS', 'LMSCNetSSBackbone', 'SegmentationHead3D']
