"""The fitting methods: one table of frozen records, read by the fitter and the benchmark.

A method is the full HMP fit or one of the paper's ablation rows. Its record says
everything that differs between them: the row label, which prior it loads (or none),
whether frames without an estimate are filled by SLERP before the fit, which stages
run, how the stages' prior weight is scaled for its prior, whether the local pose gets
a smoothness term, and which frames the benchmark scores it on.

``apply_method`` turns a preset's stage list into exactly the stages that run for a
method, once; the optimiser then loops over ``FitConfig.stages`` without asking which
method it is, and the saved fit configuration (summary.json, motion.npz) is what ran.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

#: Which of a preset's stages a method runs.
STAGE_SELECTIONS = ("none", "without-latent", "all")
#: Which frames the benchmark scores a method on: every frame with ground truth, or
#: only the frames that hold a per-frame estimate (a per-frame method has no answer elsewhere).
SCORED_FRAMES = ("all", "estimated")


@dataclass(frozen=True)
class Method:
    """One fitting method (a row of the paper's ablation, or the full method).

    ``prior``: the ``load_prior`` spec of the prior it fits with, or None (the pose is
    the initial per-frame estimate, held fixed). ``prior_weight_scale`` multiplies the
    stages' prior weight, which is set for the VAE's mean(z^2): the PCA and GMM priors
    return negative log-likelihoods in nats, far larger (measured on held-out
    generated sequences, docs/fitting.md); the zero-likelihood "none" prior gets 0 so
    the record shows no prior term. ``pose_smoothness``: keep the stages' local-pose
    smoothness weight (methods whose latent is the per-frame pose: a per-frame
    likelihood says nothing about time); otherwise it is set to 0. ``pose_residual``: keep
    the stages' per-frame pose residual (fit/config.py), for the priors that decode clips
    (VAE, PCA) and can miss a real pose; the per-frame priors' latent is the pose itself.
    """

    name: str
    label: str
    prior: str | None
    fill_gaps: bool
    stages: str
    prior_weight_scale: float = 1.0
    pose_smoothness: bool = False
    pose_residual: bool = False
    scored_frames: str = "all"

    def __post_init__(self) -> None:
        if self.stages not in STAGE_SELECTIONS:
            raise ValueError(f"method {self.name!r}: stages must be one of {STAGE_SELECTIONS}, got {self.stages!r}")
        if self.scored_frames not in SCORED_FRAMES:
            raise ValueError(f"method {self.name!r}: scored_frames must be one of {SCORED_FRAMES}")
        if (self.prior is None) != (self.stages != "all"):
            raise ValueError(f"method {self.name!r}: a prior is loaded exactly when the latent stage runs")

    @property
    def uses_prior(self) -> bool:
        return self.prior is not None


#: Every method, in the benchmark's row order.
METHOD_TABLE: tuple[Method, ...] = (
    Method("per-frame", "per-frame initialisation", prior=None, fill_gaps=False, stages="none",
           scored_frames="estimated"),
    Method("slerp", "+ SLERP over gaps", prior=None, fill_gaps=True, stages="none"),
    Method("no-prior", "no prior (pose smoothness)", prior="none", fill_gaps=True, stages="all",
           prior_weight_scale=0.0, pose_smoothness=True),
    Method("pca", "PCA prior", prior="pca", fill_gaps=True, stages="all", prior_weight_scale=0.01,
           pose_residual=True),
    Method("gmm", "GMM prior", prior="gmm", fill_gaps=True, stages="all", prior_weight_scale=1e-4,
           pose_smoothness=True),
    Method("stage1", "stage 1 (orient, transl, shape)", prior=None, fill_gaps=True, stages="without-latent"),
    Method("hmp", "stage 2 (HMP)", prior="default", fill_gaps=True, stages="all", pose_residual=True),
)
METHODS: tuple[str, ...] = tuple(m.name for m in METHOD_TABLE)
#: The full method (what ``handmotion fit`` runs).
DEFAULT_METHOD = "hmp"


def get_method(name: str) -> Method:
    """The record of method ``name``; ValueError naming the choices otherwise."""
    for m in METHOD_TABLE:
        if m.name == name:
            return m
    raise ValueError(f"unknown method {name!r}; choose from {METHODS}")


def without_residual(stage):
    """``stage`` (a ``StageConfig``) without the pose residual: neither the variable nor its
    weights (``residual``, ``residual_smooth``, ``residual_accel``), nor the whole local
    pose's acceleration weight (``pose_accel``), which holds the jitter that the residual
    adds to the decoded pose."""
    return dataclasses.replace(stage, variables=tuple(v for v in stage.variables if v != "pose_residual"),
                               weights=dataclasses.replace(stage.weights, residual=0.0, residual_smooth=0.0,
                                                           residual_accel=0.0, pose_accel=0.0))


def apply_method(stages: tuple, method: Method) -> tuple:
    """The stages (``StageConfig``s) that run for ``method``: selected by
    ``method.stages``, with the prior weight scaled, and the pose smoothness weight and
    the pose residual kept or removed, as the record says."""
    if method.stages == "none":
        return ()
    if method.stages == "without-latent":
        return tuple(s for s in stages if "latent" not in s.variables)
    out = []
    for s in stages:
        w = s.weights
        weights = dataclasses.replace(w, prior=w.prior * method.prior_weight_scale,
                                      pose_smooth=w.pose_smooth if method.pose_smoothness else 0.0)
        s = dataclasses.replace(s, weights=weights)
        out.append(s if method.pose_residual else without_residual(s))
    return tuple(out)


__all__ = ["Method", "METHOD_TABLE", "METHODS", "DEFAULT_METHOD", "get_method", "apply_method", "without_residual"]
