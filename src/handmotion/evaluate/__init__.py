"""Evaluation: metrics in millimetres (MPJPE variants, acceleration error, vertex errors, F-scores)."""

from handmotion.evaluate.metrics import (
    F_SCORE_THRESHOLDS_M,
    evaluate_motion,
    f_score,
    mpjpe,
    pa_mpjpe,
    pa_mpvpe,
    ra_acc,
    ra_mpjpe,
)

__all__ = [
    "F_SCORE_THRESHOLDS_M",
    "evaluate_motion",
    "f_score",
    "mpjpe",
    "pa_mpjpe",
    "pa_mpvpe",
    "ra_acc",
    "ra_mpjpe",
]
