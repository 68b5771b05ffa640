"""Utilities: checkpoint loading fix (torch >= 2.6), environment helpers.

Importing this package registers the checkpoint loaders (see
:mod:`sscp_plugin.utils.checkpoint`).
"""
from .arrays import to_numpy
from .checkpoint import (WEIGHTS_ONLY_ENV, WEIGHTS_ONLY_PREFIX,
                         CheckpointLoadError, apply_checkpoint_cfg,
                         get_weights_only, load_external_weights,
                         load_from_local, load_torch_file,
                         register_checkpoint_loaders, set_weights_only)
from .config import to_plain
from .setup_env import (REGISTRY_HINT, add_epoch_seed_hook,
                        register_all_modules, registry_hint,
                        setup_cpu_distributed)
from .spconv_compat import apply_spconv_cpu_fix, make_sparse_tensor

__all__ = [
    'CheckpointLoadError', 'WEIGHTS_ONLY_ENV', 'WEIGHTS_ONLY_PREFIX',
    'apply_checkpoint_cfg', 'get_weights_only', 'load_external_weights',
    'load_from_local', 'load_torch_file', 'register_checkpoint_loaders',
    'set_weights_only', 'REGISTRY_HINT', 'register_all_modules',
    'registry_hint', 'setup_cpu_distributed', 'add_epoch_seed_hook',
    'apply_spconv_cpu_fix', 'make_sparse_tensor', 'to_numpy', 'to_plain'
]
