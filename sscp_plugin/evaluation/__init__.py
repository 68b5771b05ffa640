"""Evaluation: the SSC metric and the SemanticKITTI submission writer."""
from .point_metric import (PointEvalResult, PointSegMetric,
                           evaluate_point_predictions, format_point_table,
                           point_confusion_matrix, point_metrics, point_scores)
from .ssc_metric import (SSCMetric, format_ssc_table, ssc_confusion_matrix,
                         ssc_scores)
from .submission import (SubmissionWriter, sample_sequence_frame,
                         submission_path, write_ssc_prediction)

__all__ = [
    'SSCMetric', 'ssc_confusion_matrix', 'ssc_scores', 'format_ssc_table',
    'SubmissionWriter', 'submission_path', 'write_ssc_prediction',
    'sample_sequence_frame', 'point_confusion_matrix', 'point_scores',
    'point_metrics', 'format_point_table', 'evaluate_point_predictions',
    'PointEvalResult', 'PointSegMetric'
]
