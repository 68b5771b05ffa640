"""SemCity-AE: the triplane autoencoder and its SSC wrapper."""
from .backbone import (SemCityTriplaneAE, SkipConcatMLP, TriplaneEncoder,
                       TriplaneGroupResBlock, normalize_voxel_coords,
                       positional_encoding)
from .model import (SemCityAE, dense_voxel_coords, near_surface_free_mask,
                    sample_training_queries)

__all__ = [
    'SemCityAE', 'SemCityTriplaneAE', 'TriplaneEncoder',
    'TriplaneGroupResBlock', 'SkipConcatMLP', 'normalize_voxel_coords',
    'positional_encoding', 'sample_training_queries', 'near_surface_free_mask',
    'dense_voxel_coords'
]
