"""SSC ground truth (``voxels/*.{bin,label,invalid,occluded}``) from
labelled scan sequences, by the rules of SemanticKITTI's generator
(``tools/make_ssc_labels.py``; docs/ssc_labels.md)."""
from .generator import (LAYOUTS, ScanSequence, SSCFrame, VoxelizerRules,
                        frame_is_complete, make_ssc_labels, select_frames,
                        shift_v10, voxelize_frame, write_frame)
from .kernels import invalid_grid, occlusion_grid, vote_labels

__all__ = [
    'LAYOUTS', 'ScanSequence', 'SSCFrame', 'VoxelizerRules',
    'frame_is_complete', 'make_ssc_labels', 'select_frames', 'shift_v10',
    'voxelize_frame', 'write_frame', 'invalid_grid', 'occlusion_grid',
    'vote_labels'
]
