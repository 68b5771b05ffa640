"""Built-in synthetic demo dataset (SemanticKITTI format).

Procedural street scenes (:mod:`.city`), a simulated HDL-64E-like lidar
(:mod:`.lidar`) and an emulated segmentor (:mod:`.segmentor`) make a small
tree (:mod:`.generate`) that
:class:`~sscp_plugin.datasets.SemanticKittiSSCDataset` reads like the real
data, so every tool and config runs without a download:
``ensure_demo_data('data/sscp_demo')`` or ``python tools/make_demo_data.py
data/sscp_demo``. How it is built: docs/demo_recipe.md#the-demo-data.
"""
from .generate import (DEFAULT_SEQUENCES, DEMO_VERSION, META_FILE, demo_params,
                       ensure_demo_data, generate_demo_dataset, read_demo_meta)

__all__ = [
    'DEFAULT_SEQUENCES', 'DEMO_VERSION', 'META_FILE', 'demo_params',
    'ensure_demo_data', 'generate_demo_dataset', 'read_demo_meta'
]
