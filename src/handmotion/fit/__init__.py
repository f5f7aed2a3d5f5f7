"""Fitting: stage configs, initialisation, loss terms, windows and the multi-stage optimiser."""

from handmotion.fit.api import FitResult, fit, mirror_observations
from handmotion.fit.config import FitConfig, LossWeights, StageConfig, preset

__all__ = ["FitConfig", "FitResult", "LossWeights", "StageConfig", "fit", "mirror_observations", "preset"]
