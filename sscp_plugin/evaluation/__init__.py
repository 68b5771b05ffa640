"""Evaluation: the SSC metric and the SemanticKITTI submission writer."""
from .ssc_metric import (SSCMetric, format_ssc_table, ssc_confusion_matrix,
                         ssc_scores)
from .submission import (SubmissionWriter, sample_sequence_frame,
                         submission_path, write_ssc_prediction)

__all__ = ['SSCMetric', 'ssc_confusion_matrix', 'ssc_scores',
           'format_ssc_table', 'SubmissionWriter', 'submission_path',
           'write_ssc_prediction', 'sample_sequence_frame']
