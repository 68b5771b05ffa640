"""SSC models: one sub-package per model family, shared pieces at this level.

* :mod:`.lmscnet_ss`, :mod:`.semcity_ae`, :mod:`.ssa_sc`, :mod:`.js3c_net`
  — each a ``backbone`` (plain ``nn.Module``) and a ``model`` (the mmengine
  wrapper; JS3C-Net also has its ``loss``);
* :mod:`.waffleiron` — the WaffleIron point segmentor whose predictions
  become the semantic prior (official-checkpoint compatible), with its
  preprocessing;
* :mod:`.ssc_model` (the wrappers' base classes), :mod:`.data_preprocessor`,
  :mod:`.losses`, :mod:`.utils` (the prior's BEV coding, per-batch input
  helpers) and :mod:`.layers`.

Registered in :data:`sscp_plugin.registry.MODELS` (scope ``sscp``) are the
types the configs name: ``SSCDataPreprocessor``, ``LMSCNetSS``,
``SemCityAE``, ``SSASC``, ``JS3CNet`` and ``WaffleIronSegmentor``.
Backbones and losses are built by their wrappers, not from configs, and are
not registered.
"""
from .data_preprocessor import SSCDataPreprocessor, one_hot_prior
from .js3c_net import JS3CNet
from .lmscnet_ss import LMSCNetSS
from .losses import (LovaszSoftmaxLoss, SSCCrossEntropyLoss,
                     class_weight_tensor, lovasz_softmax, lovasz_softmax_flat,
                     weighted_cross_entropy)
from .semcity_ae import (SemCityAE, dense_voxel_coords, near_surface_free_mask,
                         sample_training_queries)
from .ssa_sc import SSASC
from .ssc_model import BaseSSCModel, GridSSCModel
from .utils import prior_to_bev
from .waffleiron import WaffleIronSegmentor, load_official_checkpoint

__all__ = [
    'SSCDataPreprocessor', 'one_hot_prior', 'BaseSSCModel', 'GridSSCModel',
    'LMSCNetSS', 'prior_to_bev', 'SemCityAE', 'sample_training_queries',
    'near_surface_free_mask', 'dense_voxel_coords', 'weighted_cross_entropy',
    'lovasz_softmax', 'lovasz_softmax_flat', 'class_weight_tensor',
    'SSCCrossEntropyLoss', 'LovaszSoftmaxLoss', 'SSASC', 'JS3CNet',
    'WaffleIronSegmentor', 'load_official_checkpoint'
]
