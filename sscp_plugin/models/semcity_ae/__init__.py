"""SemCity-AE: the triplane autoencoder, its SSC wrapper and the SSC-Priors
release's variant of it (:mod:`.release`)."""
from .backbone import (QUERY_COORDS, SemCityTriplaneAE, SkipConcatMLP,
                       TriplaneEncoder, TriplaneGroupResBlock,
                       normalize_voxel_coords, positional_encoding)
from .model import (TRAIN_QUERIES, SemCityAE, dense_voxel_coords,
                    near_surface_free_mask, sample_training_queries)
from .release import (RELEASE_MODEL_OPTIONS, release_to_semcity_state_dict,
                      sample_release_queries)

__all__ = [
    'SemCityAE', 'SemCityTriplaneAE', 'TriplaneEncoder',
    'TriplaneGroupResBlock', 'SkipConcatMLP', 'normalize_voxel_coords',
    'positional_encoding', 'sample_training_queries', 'near_surface_free_mask',
    'dense_voxel_coords', 'QUERY_COORDS', 'TRAIN_QUERIES',
    'RELEASE_MODEL_OPTIONS', 'sample_release_queries',
    'release_to_semcity_state_dict'
]
