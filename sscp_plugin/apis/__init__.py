"""Offline jobs: :class:`SSCInferencer` and ``sscp-infer`` (scans of any
lidar in, completed scenes, pictures and viewers out),
:func:`precompute_priors` (a config's priors into the priors cache) and
:func:`make_pseudo_labels` (WaffleIron labels of a tree)."""
from .infer_job import VIEWER_MODES, InferSummary, infer_scans
from .inferencer import (SSCInferencer, load_ssc_checkpoint,
                         sensor_height_transform)
from .inputs import ScanInput, list_scans
from .outputs import DEFAULT_OUTPUTS, OUTPUT_KINDS
from .precompute_job import precompute_priors
from .pseudo_label_job import make_pseudo_labels

__all__ = [
    'SSCInferencer', 'load_ssc_checkpoint', 'sensor_height_transform',
    'InferSummary', 'infer_scans', 'VIEWER_MODES', 'ScanInput', 'list_scans',
    'DEFAULT_OUTPUTS', 'OUTPUT_KINDS', 'precompute_priors',
    'make_pseudo_labels'
]
