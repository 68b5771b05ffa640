"""Backbone networks (plain ``nn.Module``; the wrappers adapt their layout)."""
from .js3cnet import JS3CNetBackbone, JS3CUncertaintyLoss
from .lmscnet_ss import LMSCNetSSBackbone, SegmentationHead3D
from .ssasc import SSASCBackbone
from .semcity_ae import (SemCityTriplaneAE, SkipConcatMLP, TriplaneEncoder,
                         TriplaneGroupResBlock)

__all__ = ['LMSCNetSSBackbone', 'SegmentationHead3D', 'SemCityTriplaneAE',
           'TriplaneEncoder', 'TriplaneGroupResBlock', 'SkipConcatMLP',
           'SSASCBackbone', 'JS3CNetBackbone', 'JS3CUncertaintyLoss']
