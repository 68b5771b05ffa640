"""Backbone networks (plain ``nn.Module``; the wrappers adapt their layout)."""
from .lmscnet_ss import LMSCNetSSBackbone, SegmentationHead3D
from .semcity_ae import (SemCityTriplaneAE, SkipConcatMLP, TriplaneEncoder,
                         TriplaneGroupResBlock)

__all__ = ['LMSCNetSSBackbone', 'SegmentationHead3D', 'SemCityTriplaneAE',
           'TriplaneEncoder', 'TriplaneGroupResBlock', 'SkipConcatMLP']
