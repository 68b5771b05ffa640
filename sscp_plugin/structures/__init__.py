"""Data structures."""
from .ssc_data_sample import SSCDataSample

__all__ = ['SSCDataSample']
