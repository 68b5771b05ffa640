"""Compiled array kernels: visibility ray casting and the voxel vote.

State ids of the prior grid live in :mod:`sscp_plugin.core.prior_states`
and are re-exported here.
"""
from ..core.prior_states import (BASELINE_OCCUPIED, BASELINE_UNKNOWN,
                                 GEOMETRY_EMPTY, GEOMETRY_OCCUPIED,
                                 GEOMETRY_UNKNOWN, SEMANTIC_EMPTY,
                                 SEMANTIC_UNKNOWN, VISIBILITY_EMPTY,
                                 VISIBILITY_OCCUPIED, VISIBILITY_UNKNOWN,
                                 PriorStates, num_prior_states, prior_states)
from .raycast import (ORACLE_IGNORE_MODES, check_raycast_args,
                      occupancy_from_points, oracle_visibility,
                      raycast_visibility, raycast_visibility_torch,
                      set_threads, valid_point_mask)
from .voxel_vote import build_prior, majority_vote, prior_to_onehot

__all__ = [
    'raycast_visibility', 'raycast_visibility_torch', 'valid_point_mask',
    'check_raycast_args', 'occupancy_from_points', 'oracle_visibility',
    'set_threads', 'ORACLE_IGNORE_MODES', 'build_prior', 'majority_vote',
    'prior_to_onehot', 'PriorStates', 'prior_states', 'num_prior_states',
    'VISIBILITY_UNKNOWN', 'VISIBILITY_EMPTY', 'VISIBILITY_OCCUPIED',
    'SEMANTIC_EMPTY', 'SEMANTIC_UNKNOWN', 'GEOMETRY_OCCUPIED',
    'GEOMETRY_EMPTY', 'GEOMETRY_UNKNOWN', 'BASELINE_OCCUPIED',
    'BASELINE_UNKNOWN'
]
