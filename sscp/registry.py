"""Re-export of :mod:`sscp_plugin.registry` for mmengine's scope lookup."""
import sscp_plugin  # noqa: F401  (registers every module)
from sscp_plugin.registry import *  # noqa: F401,F403
