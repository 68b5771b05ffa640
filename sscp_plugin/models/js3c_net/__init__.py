"""JS3C-Net: the backbone (spconv 2), its uncertainty loss and wrapper."""
from .backbone import JS3CNetBackbone, js3cnet_parameter_breakdown
from .loss import JS3CUncertaintyLoss
from .model import JS3CNet

__all__ = [
    'JS3CNet', 'JS3CNetBackbone', 'JS3CUncertaintyLoss',
    'js3cnet_parameter_breakdown'
]
