"""Offline jobs: :class:`SSCInferencer` and ``sscp-infer`` (scans of any
lidar in, completed scenes, pictures and viewers out), and
:func:`precompute_priors` (a config's priors into the priors cache)."""
from .infer_job import VIEWER_MODES, InferSummary, infer_scans
from .inferencer import (SSCInferencer, load_ssc_checkpoint,
                         sensor_height_transform)
from .inputs import ScanInput, list_scans
from .outputs import DEFAULT_OUTPUTS, OUTPUT_KINDS
from .precompute_job import precompute_priors

__all__ = [
    'SSCInferencer', 'load_ssc_checkpoint', 'sensor_height_transform',
    'InferSummary', 'infer_scans', 'VIEWER_MODES', 'ScanInput', 'list_scans',
    'DEFAULT_OUTPUTS', 'OUTPUT_KINDS', 'precompute_priors'
]
