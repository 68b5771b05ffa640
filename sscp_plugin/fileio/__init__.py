"""File formats of SemanticKITTI SSC data."""
from . import layout  # noqa: F401  (the tree: SPLITS, ids, every path)
from .converters import (ConversionReport, convert_mmdet3d, convert_openpcseg,
                         convert_pointcept, parse_sequence_frame,
                         prediction_label_path, to_raw_ids)
from .io import (SSCDataError, atomic_output, atomic_save_npy,
                 atomic_write_bytes, file_sha256)
from .layout import SPLITS
from .locks import WriterLock, exclusive_lock
from .prior_cache import (CACHE_META_FILE, PRIOR_CACHE_VERSION,
                          PriorCacheError, canonical_json, diff_specs,
                          read_cache_entry, spec_key, write_cache_entry)
from .semantickitti import (check_file_size, pack_bits, read_calib,
                            read_point_labels, read_poses, read_scan,
                            read_voxel_labels, read_voxel_mask,
                            scan_num_points, unpack_bits, write_point_labels,
                            write_scan, write_voxel_labels, write_voxel_mask)

__all__ = [
    'SSCDataError', 'atomic_output', 'atomic_save_npy', 'atomic_write_bytes',
    'pack_bits', 'read_calib', 'read_point_labels', 'read_poses', 'read_scan',
    'read_voxel_labels', 'read_voxel_mask', 'unpack_bits',
    'write_point_labels', 'write_scan', 'write_voxel_labels',
    'write_voxel_mask', 'ConversionReport', 'convert_mmdet3d',
    'convert_openpcseg', 'convert_pointcept', 'parse_sequence_frame',
    'prediction_label_path', 'to_raw_ids', 'layout', 'SPLITS',
    'check_file_size', 'scan_num_points', 'WriterLock', 'exclusive_lock',
    'file_sha256'
]
__all__ += [
    'CACHE_META_FILE', 'PRIOR_CACHE_VERSION', 'PriorCacheError',
    'canonical_json', 'diff_specs', 'read_cache_entry', 'spec_key',
    'write_cache_entry'
]
