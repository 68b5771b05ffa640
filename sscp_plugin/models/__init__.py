"""SSC models: one sub-package per model family, shared pieces at this level.

:mod:`.lmscnet_ss`, :mod:`.semcity_ae`, :mod:`.ssa_sc` and :mod:`.js3c_net`
each hold a ``backbone`` (plain ``nn.Module``) and a ``model`` (the
mmengine wrapper; JS3C-Net also its ``loss``); :mod:`.waffleiron` is the
point segmentor of the semantic prior. Shared: :mod:`.ssc_model` (the
wrappers' bases), :mod:`.data_preprocessor`, :mod:`.losses`, :mod:`.utils`,
:mod:`.layers`. Registered (``MODELS``, scope ``sscp``): the wrappers,
``SSCDataPreprocessor`` and ``WaffleIronSegmentor``; backbones and losses
are built by their wrappers. See docs/priors.md#backbone-notes.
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
