"""SSC models: data preprocessor, losses, LMSCNet-SS and SemCity-AE wrappers.

Registered in :data:`sscp_plugin.registry.MODELS` (scope ``sscp``):
``SSCDataPreprocessor``, ``LMSCNetSS``, ``SemCityAE``, ``SSASC``,
``JS3CNet``, the backbones
``LMSCNetSSBackbone`` / ``SemCityTriplaneAE`` and the losses
``SSCCrossEntropyLoss`` / ``LovaszSoftmaxLoss``.
"""
from .backbones import *  # noqa: F401,F403
from .data_preprocessor import SSCDataPreprocessor, one_hot_prior
from .lmscnet import LMSCNetSS, prior_to_bev
from .losses import (LovaszSoftmaxLoss, SSCCrossEntropyLoss,
                     class_weight_tensor, lovasz_softmax, lovasz_softmax_flat,
                     weighted_cross_entropy)
from .semcity import (SemCityAE, dense_voxel_coords, near_surface_free_mask,
                      sample_training_queries)
from .js3cnet import JS3CNet
from .ssasc import SSASC
from .ssc_model import BaseSSCModel

__all__ = [
    'SSCDataPreprocessor', 'one_hot_prior', 'BaseSSCModel', 'LMSCNetSS',
    'prior_to_bev', 'SemCityAE', 'sample_training_queries',
    'near_surface_free_mask', 'dense_voxel_coords', 'weighted_cross_entropy',
    'lovasz_softmax', 'lovasz_softmax_flat', 'class_weight_tensor',
    'SSCCrossEntropyLoss', 'LovaszSoftmaxLoss', 'SSASC', 'JS3CNet'
]
