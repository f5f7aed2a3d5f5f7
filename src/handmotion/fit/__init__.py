"""Fitting: the method table, stage configs, initialisation, loss terms, windows, the
multi-stage optimiser and the root's exact solve over frames without evidence (gaps.py)."""

from handmotion.fit.api import FitResult, fit, mirror_observations
from handmotion.fit.config import FitConfig, LossWeights, StageConfig, preset
from handmotion.fit.methods import METHOD_TABLE, METHODS, Method, get_method

__all__ = ["FitConfig", "FitResult", "LossWeights", "METHODS", "METHOD_TABLE", "Method", "StageConfig", "fit",
           "get_method", "mirror_observations", "preset"]
