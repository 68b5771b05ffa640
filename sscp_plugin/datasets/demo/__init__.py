"""Built-in synthetic demo dataset (SemanticKITTI format).

Procedural street scenes, a simulated HDL-64E-like lidar and an emulated
segmentor produce a small SemanticKITTI-format tree that
:class:`~sscp_plugin.datasets.SemanticKittiSSCDataset` reads like the real
data, so every tool and config runs without downloading anything:

    >>> from sscp_plugin.datasets.demo import ensure_demo_data
    >>> root = ensure_demo_data('data/sscp_demo')  # doctest: +SKIP

or ``python tools/make_demo_data.py data/sscp_demo``.
"""
from .generate import (DEFAULT_SEQUENCES, DEMO_VERSION, META_FILE, demo_params,
                       ensure_demo_data, generate_demo_dataset, read_demo_meta)

__all__ = [
    'DEFAULT_SEQUENCES', 'DEMO_VERSION', 'META_FILE', 'demo_params',
    'ensure_demo_data', 'generate_demo_dataset', 'read_demo_meta'
]
