"""``fit``: observations of one hand track -> fitted HandMotion (Python API).

Left hands are mirrored to right hands at this boundary and back (DESIGN.md): the
prior and the optimiser only ever see right hands.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, replace

import torch

from handmotion.fit.config import FitConfig, config_to_dict, preset, without_pose_residual
from handmotion.fit.evidence import Evidence
from handmotion.fit.init import Initialization, initialize
from handmotion.fit.methods import Method, get_method
from handmotion.fit.optimize import StageReport, run_stages
from handmotion.hand.mirror import mirror_axis_angle, mirror_points
from handmotion.motion.motion import HandMotion
from handmotion.observe.observations import Observations
from handmotion.runtime import flushed_denormals, intra_op_threads

log = logging.getLogger(__name__)


@dataclass
class FitResult:
    """The fitted motion (same side and frame rate as the observations), the
    initialisation it started from, and one report per stage (loss history, time)."""

    motion: HandMotion
    init: Initialization
    stages: list[StageReport]
    config: FitConfig

    @property
    def history(self) -> dict[str, list[dict[str, float]]]:
        return {s.name: s.history for s in self.stages}


def mirror_observations(obs: Observations) -> Observations:
    """The observations of the mirrored hand seen by the same camera: camera-frame x is
    negated, so a pixel (u, v) maps to (2 cx + 2 s (v - cy) / fy - u, v); 3D inputs are
    mirrored with the DESIGN.md pair. Its own inverse."""
    K = obs.K
    kp = obs.keypoints2d_px.copy()
    u, v = kp[..., 0], kp[..., 1]
    kp[..., 0] = 2 * K[0, 2] + 2 * K[0, 1] * (v - K[1, 2]) / K[1, 1] - u
    kp[~obs.present] = 0.0

    def m_aa(a):
        return None if a is None else mirror_axis_angle(torch.tensor(a)).numpy()

    def m_pt(a):
        return None if a is None else mirror_points(torch.tensor(a)).numpy()

    return obs.replace(
        keypoints2d_px=kp, side="right" if obs.side == "left" else "left",
        landmarks3d=m_pt(obs.landmarks3d), init_global_orient=m_aa(obs.init_global_orient),
        init_hand_pose=m_aa(obs.init_hand_pose), init_transl=m_pt(obs.init_transl),
    )


def _resolve_prior(prior, method: Method):
    """The prior ``method`` fits with: None for methods without one, else the given
    MotionPrior, a ``load_prior`` spec, or (None) the method's own."""
    if not method.uses_prior:
        return None
    if prior is None or isinstance(prior, (str, os.PathLike)):
        from handmotion.prior.loading import load_prior

        return load_prior(method.prior if prior is None else prior)
    return prior


def fit(
    observations: Observations,
    prior=None,
    config: FitConfig | None = None,
    model=None,
    progress: bool = False,
    dtype: torch.dtype = torch.float32,
) -> FitResult:
    """Fit one hand track.

    Args:
        observations: the track's evidence (any side, any frame rate).
        prior: a MotionPrior, a checkpoint path/name for ``load_prior``, or None for the
            prior ``config.method``'s record names (fit/methods.py); unused by methods
            without a prior.
        config: FitConfig (default: ``preset("default")``, the full method); build one
            for a baseline with ``preset(name, method=...)``.
        model: a right-hand HandModel (default: the built-in ``openhand``).
        progress: show progress bars.

    Returns:
        FitResult whose ``motion`` has the observations' side and frame rate.
    """
    from handmotion.hand import load_hand_model

    config = config or preset("default")
    torch.manual_seed(config.seed)
    model = model or load_hand_model("openhand", side="right")
    if getattr(model, "side", "right") != "right":
        raise ValueError("fit works on right-hand models (left hands are mirrored in and out); pass the right model")
    obs = mirror_observations(observations) if observations.side == "left" else observations
    method = get_method(config.method)
    prior = _resolve_prior(prior, method)
    evidence = Evidence.from_observations(obs)  # numpy -> torch, once (float64, CPU; the objective moves it)
    if evidence.landmarks3d is None:
        config = without_pose_residual(config)  # the residual needs 3D evidence; the result records what ran
    if evidence.handedness_score is None and config.handedness_ramp is not None:
        config = replace(config, handedness_ramp=None)  # nothing to weigh by; recorded as not run
    with intra_op_threads(config.num_threads), flushed_denormals():
        init = initialize(evidence, model, fill_gaps=method.fill_gaps, shape_sd_m=config.init_shape_sd_m,
                          ik_sweeps=config.init_ik_sweeps)
        objective_evidence = (evidence if config.handedness_ramp is None
                              else evidence.weighted_by_handedness(*config.handedness_ramp))
        params, reports, weak = run_stages(objective_evidence, init, model, prior, config, progress=progress,
                                           dtype=dtype)
    hand_size = objective_evidence.hand_size_px  # what the 2D term's factor used (FitConfig.kp2d_scale)
    motion = HandMotion(
        **{k: v.detach().cpu().to(torch.float64) for k, v in params.items()}, fps=obs.fps, side="right",
        valid=evidence.present, frame_confidence=evidence.confidence.mean(-1),
        meta={"fit_config": config_to_dict(config), "init_source": init.source, "track_id": obs.track_id,
              "hand_size_px": round(hand_size, 1), "kp2d_weight_scale": round(config.kp2d_scale(hand_size), 3),
              # frames with evidence whose returned local pose is SLERP (FitConfig.gap_anchor_fraction)
              "weak_frames_interpolated": int(weak.sum()),
              "first_frame": int(obs.meta.get("first_frame", 0))},
    )
    if observations.side == "left":
        motion = motion.mirrored()
    return FitResult(motion=motion, init=init, stages=reports, config=config)
