"""SSA-SC: the three-branch backbone (spconv 2) and its wrapper."""
from .backbone import SSASCBackbone, ssasc_parameter_breakdown
from .model import SSASC

__all__ = ['SSASC', 'SSASCBackbone', 'ssasc_parameter_breakdown']
