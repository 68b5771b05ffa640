"""sscp_plugin — SSC-Priors for OpenMMLab.

Semantic and visibility input priors for lidar semantic scene completion
(Martyniuk et al., *Exploring easy boosts for lidar semantic scene
completion*, ICIP 2026), as an mmengine plugin. ``import sscp_plugin``
registers every module in the ``sscp`` scope.
"""
# isort: off
# The order is deliberate: registries and file formats before the modules
# that register into them.
from .version import __version__
from . import core, fileio, registry, structures  # noqa: F401
from . import datasets  # noqa: F401
from . import models  # noqa: F401
from . import evaluation, utils, engine  # noqa: F401
# isort: on

__all__ = ['__version__']
