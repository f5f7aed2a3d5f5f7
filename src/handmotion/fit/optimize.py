"""The multi-stage optimiser: one loop that runs a list of stage configs.

Variables (right hand, one track): per-frame global orientation (6D, as the
authors' code) and translation, one ``betas`` per track, the prior's latent
codes, one per window (fit/windows.py), and where a stage frees it a per-frame pose
residual (axis-angle, (T, 15, 3), right-multiplied onto the decoded local pose). The
loop runs ``config.stages`` as they are
(``preset`` already applied the method's record, fit/methods.py) and never asks which
method it is: a stage that frees ``latent`` decodes the local pose from the prior
over the windows, stitched and interpolated from the prior's grid to the frame
times; otherwise the local pose is the initial per-frame estimate, held fixed. The
per-frame priors (gmm, none) have the pose itself as their latent; a nonzero
``pose_smooth`` weight then adds a smoothness term on it.

Frames and joints without evidence carry zero confidence, so the 2D term gives
them no gradient; the orientation/translation data terms only count frames with
an initial estimate. What fills the gaps is the prior (or smoothness), with the pose
residual of the frames either side; where ``config.gap_pose`` is "slerp" the returned
local pose of those frames is instead SLERP between the fitted poses either side (and of
the frames of weak evidence too, with ``config.gap_anchor_fraction``).
"""

from __future__ import annotations

import contextlib
import logging
import math
import time
from dataclasses import dataclass, field
from typing import Iterator

import torch
from tqdm.auto import tqdm

from handmotion.errors import FitDivergedError
from handmotion.fit import gaps, losses
from handmotion.fit.config import FitConfig, StageConfig
from handmotion.fit.evidence import Evidence
from handmotion.fit.init import Initialization
from handmotion.fit.windows import WindowLayout, make_layout, split_windows, stitch_rotmats
from handmotion.geometry.interpolate import (
    fill_gaps_axis_angle,
    fill_gaps_linear,
    gap_neighbours,
    resample_times,
    slerp_axis_angle,
    slerp_rotmat,
    uniform_grid,
)
from handmotion.geometry.rotations import (
    axis_angle_to_rotmat,
    rot6d_to_rotmat,
    rotmat_to_axis_angle,
    rotmat_to_rot6d,
)
from handmotion.hand.joints import NUM_FINGER_JOINTS

log = logging.getLogger(__name__)

#: A stage whose loss exceeds its starting loss by this factor is treated as diverged.
DIVERGENCE_FACTOR = 1e3


@dataclass
class StageReport:
    """What one stage did: per-iteration loss terms, wall time, restarts."""

    name: str
    history: list[dict[str, float]] = field(default_factory=list)
    seconds: float = 0.0
    restarts: int = 0
    final_lr: float = 0.0  # base rate of the finished attempt (halved per restart; learning_rate schedules it)

    @property
    def final(self) -> dict[str, float]:
        return self.history[-1] if self.history else {}


class _Problem:
    """Holds the tensors of one track's fit and evaluates the objective."""

    def __init__(self, evidence: Evidence, init: Initialization, model, prior, config: FitConfig, dtype: torch.dtype):
        self.model, self.prior, self.config = model, prior, config
        self.dtype = dtype
        self.device = model.v_template.device  # device and dtype come from the inputs
        self.times_s = evidence.times_s  # the one time base (prior grid and smoothness), float64
        ev = evidence.to(dtype, self.device)
        self.K, self.keypoints, self.confidence = ev.K, ev.keypoints2d_px, ev.confidence
        self.kp2d_scale = config.kp2d_scale(evidence.hand_size_px)  # on the 2D term (FitConfig.kp2d_reference_px)
        self.landmarks3d = ev.landmarks3d  # (T, 21, 3) metres or None
        self.rate = ev.frame_rate.to(dtype)  # (T-1,) 1/s between consecutive frames
        # (T,) frames with evidence (a confident keypoint); the others are gaps, bridged by
        # their neighbours (None: no gap, or no evidence at all)
        self.has_evidence = self.confidence.sum(-1) > 0
        bridged = bool(self.has_evidence.any()) and not bool(self.has_evidence.all())
        self.gap_neighbours = gap_neighbours(self.has_evidence, self.times_s.to(self.device)) if bridged else None
        m = init.motion.to(dtype, self.device)
        self.init_present = init.present.to(self.device)
        # (T,) frames where only the root's smoothness terms act on it (solve_gap_root): neither
        # evidence nor an initial estimate, and the frames of weak evidence (gap_root_fraction)
        self.root_free = (~self.has_evidence & ~self.init_present) | (
            self.has_evidence & ~self.strong_frames(config.gap_root_fraction))
        self.orient_init = axis_angle_to_rotmat(m.global_orient)
        self.transl_init = m.transl.clone()
        self.pose_init_aa = m.hand_pose.clone()
        self.pose_init = axis_angle_to_rotmat(m.hand_pose)
        # centre of the shape prior: zero (the paper) or the initial estimate's shape
        self.betas_centre = m.betas.clone() if config.shape_prior_centre == "init" else torch.zeros_like(m.betas)
        self.vars: dict[str, torch.Tensor] = {
            "global_orient": rotmat_to_rot6d(self.orient_init).clone().requires_grad_(True),
            "transl": m.transl.clone().requires_grad_(True),
            "betas": m.betas.clone().requires_grad_(True),
        }
        self.uses_prior = any("latent" in s.variables for s in config.stages)
        if any("pose_residual" in s.variables for s in config.stages):
            # a per-frame correction (axis-angle, right-multiplied) of the decoded local pose
            self.vars["pose_residual"] = torch.zeros_like(m.hand_pose).requires_grad_(True)
        if self.uses_prior:
            if prior is None:
                raise ValueError(f"method {config.method!r} frees the latent: it needs a motion prior")
            self._setup_prior(m.hand_pose)

    # --- prior plumbing --------------------------------------------------------------------
    def _setup_prior(self, pose_aa: torch.Tensor) -> None:
        prior_fps = float(self.prior.fps)
        t_obs = self.times_s.cpu()
        t_grid = uniform_grid(float(t_obs[-1]), prior_fps)
        n_grid = len(t_grid)
        self.same_grid = n_grid == len(t_obs) and torch.allclose(t_grid, t_obs, atol=1e-4 / prior_fps)
        if not self.same_grid:
            # grid -> frame times (decoded pose), frame times -> grid (initial latent)
            g0, g1, ga = resample_times(t_grid, t_obs)
            self.g0, self.g1, self.g_alpha = g0.to(self.device), g1.to(self.device), ga.to(self.dtype).to(self.device)
            o0, o1, oa = resample_times(t_obs, t_grid)
            o0, o1, oa = o0.to(self.device), o1.to(self.device), oa.to(self.dtype).to(self.device)
            pose_grid = slerp_axis_angle(pose_aa[o0], pose_aa[o1], oa[:, None].expand(-1, NUM_FINGER_JOINTS))
        else:
            pose_grid = pose_aa
        self.layout: WindowLayout = make_layout(n_grid, int(self.prior.clip_length), self.config.overlap).to(self.device)
        with torch.no_grad():
            latent = self.prior.initial_latent(split_windows(pose_grid, self.layout).to(self.dtype))
        self.vars["latent"] = latent.detach().clone().to(self.dtype).requires_grad_(True)

    def decoded_pose(self) -> torch.Tensor:
        """(T, 15, 3, 3) local pose at the frame times, from the latent."""
        windows = self.prior.decode(self.vars["latent"])  # (B, W, 15, 3, 3)
        grid = stitch_rotmats(windows, self.layout)
        if self.same_grid:
            return grid
        return slerp_rotmat(grid[self.g0], grid[self.g1], self.g_alpha[:, None].expand(-1, grid.shape[1]))

    # --- objective ---------------------------------------------------------------------------
    def pose(self, stage: StageConfig) -> torch.Tensor:
        """(T, 15, 3, 3) local pose of ``stage``."""
        if "latent" not in stage.variables:
            return self.pose_init
        pose = self.decoded_pose()
        if "pose_residual" in stage.variables:
            pose = pose @ axis_angle_to_rotmat(self.residual())
        return pose

    def residual(self) -> torch.Tensor:
        """(T, 15, 3) axis-angle pose residual as applied: the variable on frames with
        evidence, linear in time between the nearest of them on the frames without (held
        past the first and last), so a gap carries its neighbours' correction."""
        r = self.vars["pose_residual"]
        if self.gap_neighbours is None:
            return r
        return fill_gaps_linear(r, self.has_evidence, neighbours=self.gap_neighbours)

    def strong_frames(self, fraction: float | None) -> torch.Tensor:
        """(T,) bool frames with evidence whose summed keypoint confidence is at least
        ``fraction`` of the track's median over them (every frame with evidence where
        ``fraction`` is None or no frame would reach it)."""
        if fraction is None or not bool(self.has_evidence.any()):
            return self.has_evidence
        strength = self.confidence.sum(-1)  # (T,) summed keypoint confidence
        strong = self.has_evidence & (strength >= fraction * strength[self.has_evidence].median())
        return strong if bool(strong.any()) else self.has_evidence

    def pose_anchors(self) -> torch.Tensor:
        """(T,) bool frames that keep their fitted local pose under ``gap_pose`` "slerp":
        ``strong_frames`` at ``gap_anchor_fraction``."""
        return self.strong_frames(self.config.gap_anchor_fraction)

    def fill_gap_pose(self, pose_aa: torch.Tensor, anchors: torch.Tensor) -> torch.Tensor:
        """(T, 15, 3) axis-angle local pose with the frames outside ``anchors`` (T,)
        (``pose_anchors``) replaced by SLERP in time between the nearest anchors
        (``gap_pose`` "slerp")."""
        if bool(anchors.all()) or not bool(anchors.any()):
            return pose_aa
        return fill_gaps_axis_angle(pose_aa, anchors, self.times_s.to(self.device))

    def solve_gap_root(self, stage: StageConfig) -> None:
        """Replace the orientation and translation of the frames with neither evidence nor
        an initial estimate by the minimiser of ``stage``'s smoothness terms there
        (fit/gaps.py): linear solves of the translation and of the orientation's rotation
        vectors about the gap's anchor (SLERP without an acceleration weight), the
        acceleration weights ``FitConfig.gap_transl_accel`` and ``gap_orient_accel`` where set."""
        free = self.root_free
        w = stage.weights
        with torch.no_grad():
            if "transl" in stage.variables and (w.transl_smooth or w.transl_accel):
                accel = w.transl_accel if self.config.gap_transl_accel is None else self.config.gap_transl_accel
                self.vars["transl"].copy_(gaps.solve_path(self.vars["transl"], free, self.rate, w.transl_smooth, accel))
            if "global_orient" in stage.variables and w.orient_smooth:
                rot6d = self.vars["global_orient"]
                aa = rotmat_to_axis_angle(rot6d_to_rotmat(rot6d))
                accel = w.orient_accel if self.config.gap_orient_accel is None else self.config.gap_orient_accel
                filled = gaps.solve_rotations(aa, free, self.rate, w.orient_smooth, accel)
                rot6d.copy_(torch.where(free[:, None], rotmat_to_rot6d(axis_angle_to_rotmat(filled)), rot6d))

    def current(self, stage: StageConfig) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        orient = rot6d_to_rotmat(self.vars["global_orient"])
        return orient, self.pose(stage), self.vars["transl"], self.vars["betas"]

    def joints_cam(self, orient: torch.Tensor, pose: torch.Tensor, transl: torch.Tensor, betas: torch.Tensor) -> torch.Tensor:
        """(T, 21, 3) camera-frame joints through the layer's joints-only path."""
        rotmats = torch.cat([orient[:, None], pose], dim=1)
        return self.model.joints_from_rotmats(rotmats, betas, transl)

    def terms(self, stage: StageConfig) -> dict[str, torch.Tensor]:
        w = stage.weights
        orient, pose, transl, betas = self.current(stage)
        out: dict[str, torch.Tensor] = {}
        use_landmarks = bool(w.landmarks3d) and self.landmarks3d is not None
        if w.kp2d or use_landmarks:
            joints = self.joints_cam(orient, pose, transl, betas)
        if w.kp2d:
            out["kp2d"] = self.kp2d_scale * losses.keypoint_reprojection_loss(
                joints, self.keypoints, self.confidence, self.K, self.config.gm_sigma_px)
        if use_landmarks:
            out["landmarks3d"] = losses.landmark3d_loss(joints, self.landmarks3d, self.confidence, self.config.gm_sigma_m)
        if w.orient:
            out["orient"] = losses.orientation_data_loss(orient, self.orient_init, self.init_present)
        if w.transl:
            out["transl"] = losses.translation_data_loss(transl, self.transl_init, self.init_present)
        if w.shape:
            out["shape"] = losses.shape_prior_loss(betas - self.betas_centre)
        if w.orient_smooth:
            out["orient_smooth"] = losses.rotation_smoothness_loss(orient, self.rate)
        if w.orient_accel:
            out["orient_accel"] = losses.rotation_acceleration_loss(orient, self.rate)
        if w.transl_smooth:
            out["transl_smooth"] = losses.translation_smoothness_loss(transl, self.rate)
        if w.transl_accel:
            out["transl_accel"] = losses.translation_acceleration_loss(transl, self.rate)
        if w.prior and "latent" in stage.variables:
            out["prior"] = self.prior.latent_nll(self.vars["latent"]).mean()
        if "pose_residual" in stage.variables:
            r = self.residual()
            if w.residual:
                out["residual"] = losses.pose_residual_loss(r)
            if w.residual_smooth:
                out["residual_smooth"] = losses.translation_smoothness_loss(r.reshape(r.shape[0], -1), self.rate)
            if w.residual_accel:
                out["residual_accel"] = losses.translation_acceleration_loss(r.reshape(r.shape[0], -1), self.rate)
        if w.pose_smooth and "latent" in stage.variables:
            out["pose_smooth"] = losses.rotation_smoothness_loss(pose, self.rate)
        if w.pose_accel and "latent" in stage.variables:
            out["pose_accel"] = losses.rotation_acceleration_loss(pose, self.rate)
        return out

    def snapshot(self) -> dict[str, torch.Tensor]:
        return {k: v.detach().clone() for k, v in self.vars.items()}

    def restore(self, state: dict[str, torch.Tensor]) -> None:
        with torch.no_grad():
            for k, v in state.items():
                self.vars[k].copy_(v)


def _weighted_total(terms: dict[str, torch.Tensor], stage: StageConfig) -> torch.Tensor:
    return sum(getattr(stage.weights, name) * value for name, value in terms.items())


def _run_stage(problem: _Problem, stage: StageConfig, progress: bool) -> StageReport:
    report = StageReport(stage.name)
    params = [problem.vars[v] for v in stage.variables if v in problem.vars]
    start_state = problem.snapshot()
    lr = stage.lr
    t0 = time.perf_counter()
    for attempt in range(stage.max_restarts + 1):
        opt = torch.optim.Adam(params, lr=lr)
        report.history.clear()
        first = None
        failed = False
        bar = tqdm(range(stage.iterations), desc=f"fit {stage.name}", disable=not progress, leave=False)
        for t in bar:
            for group in opt.param_groups:
                group["lr"] = stage.learning_rate(lr, t)
            opt.zero_grad(set_to_none=True)
            terms = problem.terms(stage)
            total = _weighted_total(terms, stage)
            value = float(total.detach())
            first = value if first is None else first
            if not math.isfinite(value) or value > DIVERGENCE_FACTOR * max(first, 1e-8):
                failed = True
                break
            total.backward()
            torch.nn.utils.clip_grad_norm_(params, stage.grad_clip)
            opt.step()
            report.history.append({"total": value, **{k: float(v.detach()) for k, v in terms.items()}})
            if progress:
                bar.set_postfix(loss=f"{value:.4g}")
        if not failed:
            break
        report.restarts += 1
        log.info("stage %s diverged (loss %s); restarting at half the learning rate (%g)", stage.name, value, lr / 2)
        problem.restore(start_state)
        lr /= 2
    else:
        problem.restore(start_state)
        raise FitDivergedError(f"stage {stage.name} diverged {stage.max_restarts + 1} times; check the inputs (keypoints, K)")
    if problem.config.solve_gap_root:
        problem.solve_gap_root(stage)
    with torch.no_grad():
        final_terms = problem.terms(stage)
        report.history.append({"total": float(_weighted_total(final_terms, stage)), **{k: float(v) for k, v in final_terms.items()}})
    report.seconds = time.perf_counter() - t0
    report.final_lr = lr
    return report


@contextlib.contextmanager
def _frozen(module: torch.nn.Module | None) -> Iterator[None]:
    """The prior's own weights take no gradient inside the block (only the latent is
    optimised): backward skips their weight gradients, about a quarter of stage 2's time,
    and nothing accumulates in their ``.grad``. Restored afterwards."""
    params = [p for p in module.parameters() if p.requires_grad] if isinstance(module, torch.nn.Module) else []
    for p in params:
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p in params:
            p.requires_grad_(True)


def run_stages(
    evidence: Evidence, init: Initialization, model, prior, config: FitConfig, progress: bool = True,
    dtype: torch.dtype = torch.float32,
) -> tuple[dict[str, torch.Tensor], list[StageReport]]:
    """Run ``config.stages`` on a right-hand track.

    Returns the final parameters (global_orient (T,3), hand_pose (T,15,3), transl (T,3),
    betas (10,), axis-angle), one report per stage that ran, and the (T,) bool frames with
    evidence whose returned local pose is SLERP instead of their own (``pose_anchors``).
    """
    stages = list(config.stages)
    with _frozen(prior):
        problem = _Problem(evidence, init, model, prior, config, dtype)
        reports = [_run_stage(problem, stage, progress) for stage in stages]
    last = stages[-1] if stages else None
    with torch.no_grad():
        if last is None:
            orient, pose = problem.orient_init, problem.pose_init
            transl, betas = problem.transl_init, problem.vars["betas"]
        else:
            orient, pose, transl, betas = problem.current(last)
        pose_aa = rotmat_to_axis_angle(pose).detach()
        weak = torch.zeros_like(problem.has_evidence)
        if last is not None and "latent" in last.variables and config.gap_pose == "slerp":
            anchors = problem.pose_anchors()
            pose_aa = problem.fill_gap_pose(pose_aa, anchors)
            weak = problem.has_evidence & ~anchors
        params = {
            "global_orient": rotmat_to_axis_angle(orient).detach(),
            "hand_pose": pose_aa,
            "transl": transl.detach().clone(),
            "betas": betas.detach().clone(),
        }
    return params, reports, weak.cpu()

