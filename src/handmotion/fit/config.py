"""Fitting configuration: stage configs (frozen dataclasses) and named presets.

The fitter is a list of stages run through one loop (fit/optimize.py). A stage names
the variables it frees, its iterations, learning rate schedule and loss weights.
Loss weights live here, never in function defaults.

Presets
-------
``paper``: the coefficients of the paper's Table "Multi-stage optimization loss
coefficients" (Duran et al. 2024, Tab. 2): stage 1 lambda_o=3, lambda_tr=1,
lambda_os=1, lambda_ts=5, lambda_beta=3, lambda_2D=0.05; stage 2 lambda_o=2,
lambda_tr=1, lambda_os=1, lambda_beta=10, lambda_2D=0.05, lambda_MP=300 (no
translation smoothness listed for stage 2, so 0). Iterations, lr 0.05, the
StepLR(200, 0.7) schedule and gradient clipping at 5 are the authors' code's.

``default``: the paper's terms with these changes (the first four measured on held-out
generated sequences with 30% of frames missing, those of issue 12 on its real-evidence
tuning splits; docs/fitting.md): the orientation data
weight is 10 in both stages (paper: 3 and 2), stage 2 keeps the translation
smoothness of stage 1 (lambda_ts=5; without it the per-frame translation jitters
in 2D), the prior weight is 3 (paper: 300, which for the shipped prior's latent
scale pins the latent to the prior mean and loses the 2D evidence), and the shape
prior is centred on the initial estimate's betas instead of zero (the per-frame
estimate carries the hand's size; pulling it to the mean hand trades size for
depth); and (issue 12) stage 2 keeps the per-frame 3D landmarks (MediaPipe's world
landmarks) in the objective, a robust centroid-relative term (``DEFAULT_LANDMARKS3D_WEIGHT``):
without it, on real motion with exact evidence, the 2D term alone pulls the fit away from
its near-perfect start (the hand model's keypoints differ from a tracker's by a few mm, and
2D says nothing about depth); and (issue 12) both stages penalise the translation's
acceleration (``DEFAULT_TRANSL_ACCEL_WEIGHT``; not in the paper) and halve the learning
rate every 50 iterations (``DEFAULT_LR_STEP``), which stop the per-frame translation
jittering, and (issue 12) bring it linearly towards zero over each stage's last third
(``DEFAULT_LR_ANNEAL``), so that the fit returns a converged iterate, after raising it
linearly over each stage's first tenth (``DEFAULT_LR_WARMUP``); and (issue 12)
stage 2 of the clip priors (VAE, PCA) frees a per-frame pose residual on the decoded
pose, held by its size and its velocity (``DEFAULT_RESIDUAL_WEIGHT``), so that the fit
can keep real motion the prior does not reproduce (linear in time over frames without
evidence), with the 3D landmark weight lowered to 1e5 (``fit``
drops the residual where the evidence has no 3D landmarks: ``without_pose_residual``); and
(issue 12) the local pose returned on frames without evidence is SLERP between the fitted
poses either side (``DEFAULT_GAP_POSE``), not the prior's decode; and (issue 12) the
objective weighs each frame's keypoints by the detector's certainty about the hand's side
(``DEFAULT_HANDEDNESS_RAMP``; evidence without a handedness score is unchanged); and (issue
12) the 2D term of every hand weighs what it would weigh on a hand of
``DEFAULT_KP2D_REFERENCE_PX`` pixels (smaller hands up, larger ones down); and (issue
12) after each stage the orientation and translation over frames without evidence are
solved exactly for the stage's smoothness terms (``solve_gap_root``, fit/gaps.py): Adam
leaves a long gap's slow modes far from their minimiser, and the fitted hand then bulges
away from its path where nothing is seen; that solve weighs the translation's acceleration
by ``DEFAULT_GAP_TRANSL_ACCEL``, so a hand keeps its speed into a gap, and the
orientation's by ``DEFAULT_GAP_ORIENT_ACCEL``, so it keeps its rate of turn; and (issue 12) the
returned local pose of a frame whose keypoints are much less confident than its track's
usual is SLERP between the stronger frames either side, as over a gap
(``DEFAULT_GAP_ANCHOR_FRACTION``); and (issue 12) the initialisation from a detector's
landmarks takes the shape from noise-corrected bone lengths (``DEFAULT_INIT_SHAPE_SD_M``)
and restarts every frame of its IK from the neighbours' solutions either side
(``DEFAULT_INIT_IK_SWEEPS``); and (issue 12) stage 2 penalises the acceleration of the
hand's orientation and of the pose residual (``DEFAULT_ORIENT_ACCEL_WEIGHT``,
``DEFAULT_RESIDUAL_ACCEL_WEIGHT``), which removes the fit's frame-to-frame jitter, and
(issue 12) that of the whole local pose (``DEFAULT_POSE_ACCEL_WEIGHT``), which removes the
fingers' jitter that the decoded pose and its residual make together.
Iterations 100 + 150: as accurate as 150 + 250 and 400 + 400 on the measured sequences, and
inside the 10 s budget for 300 frames (docs/fitting.md).

``fast``: ``default`` with 60 + 100 iterations.

Normalisation (the authors' code, whose weights these are): data and smoothness
terms are means over frames, the 2D term sums over the 21 joints and averages over
frames, the prior term is the prior's ``latent_nll`` averaged over windows.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from handmotion.fit.methods import DEFAULT_METHOD, METHODS, apply_method, get_method, without_residual

#: Variables a stage may free.
VARIABLES = ("global_orient", "transl", "betas", "latent", "pose_residual")


@dataclass(frozen=True)
class LossWeights:
    """Coefficients of the objective's terms (the paper's lambdas)."""

    orient: float = 0.0  # lambda_o: squared geodesic distance to the initial orientation
    transl: float = 0.0  # lambda_tr: squared distance to the initial translation (m^2)
    shape: float = 0.0  # lambda_beta: |betas|^2
    orient_smooth: float = 0.0  # lambda_os: (fps * geodesic(R_t+1, R_t))^2 / 2
    orient_accel: float = 0.0  # |change of the body-frame angular velocity over the time steps|^2 / 2 (rad^2/s^4); not in the paper
    transl_smooth: float = 0.0  # lambda_ts: (fps * |tau_t+1 - tau_t|)^2 / 2 (m^2/s^2)
    transl_accel: float = 0.0  # |second difference of tau over the time steps|^2 / 2 (m^2/s^4); not in the paper
    kp2d: float = 0.0  # lambda_2D: confidence-weighted Geman-McClure of the reprojection error (px^2)
    prior: float = 0.0  # lambda_MP: the prior's negative log-likelihood of the latent
    pose_smooth: float = 0.0  # the "no prior" baseline's smoothness of the local pose (rad^2/s^2)
    pose_accel: float = 0.0  # |change of each joint's body-frame angular velocity|^2 / 2 of the local pose, averaged over joints (rad^2/s^4); not in the paper
    landmarks3d: float = 0.0  # lambda_3D: confidence-weighted Geman-McClure of the centroid-relative 3D landmark error (m^2)
    residual: float = 0.0  # |per-frame pose residual on the decoded pose|^2 summed over the 15 joints (rad^2); not in the paper
    residual_smooth: float = 0.0  # (rate * |r_t+1 - r_t|)^2 / 2 of that residual, summed over joints (rad^2/s^2); not in the paper
    residual_accel: float = 0.0  # |second difference of that residual over the time steps|^2 / 2, summed over joints (rad^2/s^4); not in the paper


@dataclass(frozen=True)
class StageConfig:
    """One optimisation stage: which variables move, for how long, under which weights."""

    name: str
    variables: tuple[str, ...]
    iterations: int
    lr: float
    weights: LossWeights
    lr_step: int = 200  # StepLR step (iterations)
    lr_gamma: float = 0.7  # StepLR factor
    # fraction of the iterations, at the stage's end, over which the learning rate falls
    # linearly towards zero (times (iterations - t) / (fraction * iterations) at iteration t),
    # so that the stage returns a converged iterate, not one of Adam's steps about the
    # minimum; 0: none (the authors')
    lr_anneal: float = 0.0
    # fraction of the iterations, at the stage's start, over which the learning rate rises
    # linearly from 1 / (fraction * iterations) of its value (times (t + 1) / (fraction *
    # iterations) at iteration t): Adam's first step moves every variable by the full rate
    # in the sign of its gradient (metres for the translation); 0: none (the authors')
    lr_warmup: float = 0.0
    grad_clip: float = 5.0  # max gradient norm
    max_restarts: int = 3  # NaN/divergence guard: restarts at half the learning rate

    def __post_init__(self) -> None:
        unknown = [v for v in self.variables if v not in VARIABLES]
        if unknown:
            raise ValueError(f"stage {self.name!r}: unknown variables {unknown}; choose from {VARIABLES}")
        if "pose_residual" in self.variables and "latent" not in self.variables:
            raise ValueError(f"stage {self.name!r}: a pose residual corrects the decoded pose: it needs 'latent' too")
        if self.iterations < 0 or self.lr <= 0:
            raise ValueError(f"stage {self.name!r}: iterations must be >= 0 and lr > 0")
        for field in ("lr_anneal", "lr_warmup"):
            if not 0.0 <= getattr(self, field) <= 1.0:
                raise ValueError(f"stage {self.name!r}: {field} must be a fraction in [0, 1], got {getattr(self, field)}")

    def learning_rate(self, base: float, t: int) -> float:
        """The learning rate of iteration ``t`` (0-based) from ``base``: times ``lr_gamma``
        every ``lr_step`` iterations (StepLR), times the ``lr_warmup`` and ``lr_anneal`` ramps."""
        lr = base * self.lr_gamma ** (t // self.lr_step)
        warmup, anneal = self.lr_warmup * self.iterations, self.lr_anneal * self.iterations
        if warmup > 0:
            lr *= min(1.0, (t + 1) / warmup)
        if anneal > 0:
            lr *= min(1.0, (self.iterations - t) / anneal)
        return lr


#: The returned local pose on frames without evidence (no confident keypoint) of a fit
#: that frees the latent: "fitted" (what the stages produced there: the prior's decoded
#: pose, or the smoothed pose of the per-frame priors; the paper) or "slerp" (SLERP in time
#: between the fitted poses of the nearest frames with evidence, held past the first and
#: last). ``paper`` uses "fitted", ``default`` and ``fast`` ``DEFAULT_GAP_POSE``.
GAP_POSES = ("fitted", "slerp")


@dataclass(frozen=True)
class FitConfig:
    """Everything the fitter needs besides the observations and the prior.

    ``stages`` are exactly the stages that run (``preset`` applies the method's record,
    fit/methods.py); ``method`` names that record (prior, gap filling, scoring).
    """

    stages: tuple[StageConfig, ...]
    method: str = DEFAULT_METHOD
    gm_sigma_px: float = 40.0  # Geman-McClure scale; the authors' code uses 40 px
    gm_sigma_m: float = 0.01  # Geman-McClure scale of the 3D landmark term (metres)
    # The 2D weights hold for a hand of this many pixels: a track whose hand is S pixels
    # (median keypoint-box diagonal, Evidence.hand_size_px) has its 2D term times
    # (kp2d_reference_px / S)^2, so a given error relative to the hand weighs what it weighs
    # on a hand of the reference size (kp2d_scale; gm_sigma_px stays in image pixels);
    # None: image pixels for every hand (the paper).
    kp2d_reference_px: float | None = None
    # False: only smaller hands are weighed up (the factor is at least 1) and larger ones
    # keep the weights in image pixels; True: larger hands are weighed down as well
    kp2d_reference_lightens: bool = False
    overlap: int = 16  # frames shared by neighbouring prior windows (authors' code: 16)
    seed: int = 0
    preset: str = "custom"
    shape_prior_centre: str = "zero"  # "zero" (the paper: |betas|^2) or "init" (|betas - initial betas|^2)
    # the initial shape from a detector's landmarks (fit/init.py, landmark_ik_config): bone
    # lengths corrected for the landmarks' noise under a shape prior for distances known to
    # about this many metres; None: the IK's own shape fit (mean lengths, then the positions)
    init_shape_sd_m: float | None = None
    # sweeps of the initial IK on a detector's landmarks that restart every frame from the
    # solutions of the nearest frames with evidence either side and keep whichever has the
    # lower IK energy (fit/init.py, landmark_ik_config); None: the IK's own warm starts (from
    # the predecessor, frames above 4x its energy, 2 sweeps)
    init_ik_sweeps: int | None = None
    gap_pose: str = "fitted"  # the local pose returned on frames without evidence: GAP_POSES
    # with gap_pose "slerp": frames whose summed keypoint confidence is below this fraction
    # of the track's median (over frames with evidence) do not anchor the SLERP, they are
    # filled as gap frames are (None: every frame with evidence anchors it)
    gap_anchor_fraction: float | None = None
    # with solve_gap_root: frames whose summed keypoint confidence is below this fraction of
    # the track's median (over frames with evidence) have their root solved as gap frames'
    # is, from the stronger frames either side (None: only frames without evidence; no
    # preset sets it: tried on issue 12 and not shipped, docs/benchmarks.md "The root over
    # weak frames")
    gap_root_fraction: float | None = None
    # after each stage, the orientation and translation of frames with neither evidence nor
    # an initial estimate are replaced by the exact minimiser of the stage's smoothness
    # terms there (fit/gaps.py); False: what Adam left there (the paper)
    solve_gap_root: bool = False
    # the translation acceleration weight of that solve (None: the stage's transl_accel);
    # it sets how far a hand keeps its speed into a gap, apart from the frames with evidence
    gap_transl_accel: float | None = None
    # the orientation acceleration weight of that solve (None: the stage's orient_accel)
    # against the stage's orient_smooth; 0: SLERP over the gap
    gap_orient_accel: float | None = None
    num_threads: int | None = 1  # intra-op threads while fitting (handmotion/runtime.py); None: torch's setting
    # (lo, hi): keypoint confidence times a ramp of the detector's certainty about the
    # hand's side, max(s, 1 - s) of the handedness score s (0 at lo, 1 at hi; fit/evidence.py);
    # None: the observations' confidence as it is.
    handedness_ramp: tuple[float, float] | None = None

    def kp2d_scale(self, hand_size_px: float) -> float:
        """The factor on the 2D term of a track whose hand is ``hand_size_px`` pixels
        (``kp2d_reference_px``; >= 1 unless ``kp2d_reference_lightens``)."""
        if self.kp2d_reference_px is None:
            return 1.0
        factor = (self.kp2d_reference_px / hand_size_px) ** 2
        return factor if self.kp2d_reference_lightens else max(1.0, factor)

    def __post_init__(self) -> None:
        if self.shape_prior_centre not in ("zero", "init"):
            raise ValueError(f"shape_prior_centre must be 'zero' or 'init', got {self.shape_prior_centre!r}")
        if self.gap_pose not in GAP_POSES:
            raise ValueError(f"gap_pose must be one of {GAP_POSES}, got {self.gap_pose!r}")
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {self.method!r}")
        if self.handedness_ramp is not None and not 0.5 <= self.handedness_ramp[0] < self.handedness_ramp[1] <= 1.0:
            raise ValueError(f"handedness_ramp must be (lo, hi) with 0.5 <= lo < hi <= 1, got {self.handedness_ramp}")
        if self.gap_transl_accel is not None and not self.gap_transl_accel >= 0:
            raise ValueError(f"gap_transl_accel must be >= 0 or None, got {self.gap_transl_accel}")
        if self.gap_orient_accel is not None and not self.gap_orient_accel >= 0:
            raise ValueError(f"gap_orient_accel must be >= 0 or None, got {self.gap_orient_accel}")
        if self.gap_anchor_fraction is not None and not self.gap_anchor_fraction > 0:
            raise ValueError(f"gap_anchor_fraction must be > 0 or None, got {self.gap_anchor_fraction}")
        if self.gap_root_fraction is not None and not self.gap_root_fraction > 0:
            raise ValueError(f"gap_root_fraction must be > 0 or None, got {self.gap_root_fraction}")
        if self.kp2d_reference_px is not None and not self.kp2d_reference_px > 0:
            raise ValueError(f"kp2d_reference_px must be > 0 or None, got {self.kp2d_reference_px}")
        if self.init_shape_sd_m is not None and not self.init_shape_sd_m > 0:
            raise ValueError(f"init_shape_sd_m must be > 0 or None, got {self.init_shape_sd_m}")
        if self.init_ik_sweeps is not None and self.init_ik_sweeps < 1:
            raise ValueError(f"init_ik_sweeps must be >= 1 or None, got {self.init_ik_sweeps}")
        if self.overlap < 0:
            raise ValueError(f"overlap must be >= 0, got {self.overlap}")
        if any("latent" in s.variables for s in self.stages) != get_method(self.method).uses_prior:
            raise ValueError(f"method {self.method!r}: its stages must free the latent exactly when it uses a prior "
                             "(build the config with preset(name, method=...))")


#: Iterations per stage of the ``paper`` (the authors' code), ``default`` and ``fast``
#: presets (measured in docs/fitting.md).
PAPER_ITERATIONS = (400, 400)
DEFAULT_ITERATIONS = (100, 150)
FAST_ITERATIONS = (60, 100)
PRESETS = ("paper", "default", "fast")


def paper_stages(iterations: tuple[int, int] = PAPER_ITERATIONS, lr: float = 0.05) -> tuple[StageConfig, StageConfig]:
    """The paper's two stages (Tab. 2 coefficients) with the given iteration counts."""
    stage1 = StageConfig(
        name="stage1",
        variables=("global_orient", "transl", "betas"),
        iterations=iterations[0],
        lr=lr,
        weights=LossWeights(orient=3.0, transl=1.0, orient_smooth=1.0, transl_smooth=5.0, shape=3.0, kp2d=0.05),
    )
    stage2 = StageConfig(
        name="stage2",
        variables=("global_orient", "transl", "betas", "latent"),
        iterations=iterations[1],
        lr=lr,
        # pose_smooth: kept only for the methods whose latent is the per-frame pose (fit/methods.py).
        weights=LossWeights(orient=2.0, transl=1.0, orient_smooth=1.0, shape=10.0, kp2d=0.05, prior=300.0, pose_smooth=1.0),
    )
    return stage1, stage2


#: Stage 2's 3D landmark weight in ``default`` and ``fast`` (issue 12, docs/benchmarks.md).
#: Introduced at 3e5 (real-motion training split: with exact evidence the fit then keeps
#: its per-frame start, 3.57 mm against 3.31, 5.72 without the term; with the protocol's
#: simulated landmarks 8.74 mm against 10.09 without it); lowered to 1e5 together with the
#: pose residual below, chosen on the rendered and video tuning splits, where MediaPipe's
#: landmarks are wrong as a whole hand and a heavier 3D term follows them.
DEFAULT_LANDMARKS3D_WEIGHT = 1e5
#: Stage 2's per-frame pose residual in ``default`` and ``fast`` (issue 12; not in the
#: paper): a rotation per joint and frame right-multiplied onto the clip prior's decoded
#: pose, held by |r|^2 (``residual``, rad^2) and its velocity (``residual_smooth``,
#: rad^2/s^2). The VAE's and the PCA prior's reconstruction of real motion they were not
#: trained on loses 2.5-3.7 mm (docs/benchmarks.md); without a residual the fit cannot
#: return to a near-perfect per-frame start (exact evidence on grab__right_12: stage 2 4.10
#: mm against its initialisation's 3.22). The velocity term keeps detector noise out (a
#: residual without it: 10.54 mm against 9.43 on the real-motion training split). Chosen
#: on the rendered, video and real-motion tuning splits
#: (``benchmarks/rendered_tuning.py``, ``video_tuning.py``, ``real_motion_diagnostics.py``).
DEFAULT_RESIDUAL_WEIGHT = 10.0
DEFAULT_RESIDUAL_SMOOTH_WEIGHT = 3.0
#: Stage 2's acceleration terms in ``default`` and ``fast`` (issue 12; not in the paper):
#: the hand's orientation (``orient_accel``, the change of its body-frame angular velocity,
#: rad^2/s^4) and the pose residual's (``residual_accel``, rad^2/s^4 summed over joints).
#: The velocity terms alone leave a frame-to-frame jitter in the fit of noisy landmarks;
#: an acceleration term is zero at constant velocity, so it suppresses that jitter at
#: little cost to a moving hand. Chosen on the three tuning splits against
#: orientation 3e-4 to 1e-2 and residual 3e-3 to 0.1 alone (docs/benchmarks.md, "Stage 2's
#: acceleration terms"). Over frames without evidence the orientation's solve
#: (``solve_gap_root``) has its own, heavier acceleration weight (``DEFAULT_GAP_ORIENT_ACCEL``).
DEFAULT_ORIENT_ACCEL_WEIGHT = 1e-3
DEFAULT_RESIDUAL_ACCEL_WEIGHT = 3e-3
#: Stage 2's acceleration weight of the whole local pose in ``default`` and ``fast`` (issue
#: 12; not in the paper): ``pose_accel``, the change of each joint's body-frame angular
#: velocity (rad^2/s^4, averaged over the 15 joints) of the decoded pose times its
#: residual. The residual's own term leaves the jitter the decode and the residual make
#: together; on noisy 3D landmarks the fitted fingers still shook from frame to frame.
#: It runs with the residual and is dropped with it (``methods.without_residual``: 2D
#: evidence, the per-frame priors). Chosen on the three tuning splits against 3e-4 to 0.1
#: (docs/benchmarks.md, "The local pose's acceleration"): the heaviest weight at which the
#: real-motion training split's PA-MPJPE stays level; 1e-2, better on the tuning renders,
#: held back a fast pinch (the test suite's quick rendered case fell behind its per-frame
#: estimate).
DEFAULT_POSE_ACCEL_WEIGHT = 3e-3


#: Weight of the translation's acceleration term in both stages of ``default`` and
#: ``fast`` (issue 12, chosen on the video protocol's tuning clips:
#: ``python benchmarks/video_tuning.py``, table in docs/benchmarks.md). The paper's
#: velocity term (lambda_ts) is far too weak against the 2D term to stop the per-frame
#: translation jittering (the video protocol's human_hand_video: the fitted wrist's largest
#: frame-to-frame move 0.089 hand sizes against the detections' 0.048), and made strong
#: enough it holds back fast hands; an
#: acceleration term leaves motion at constant velocity free and carries a hand
#: through an occlusion at its speed. 0.1, not the tuning clips' marginally better 0.3:
#: with 2D keypoints alone (no 3D landmarks) the heavier weight holds back a hand that
#: changes speed and the pose pays (docs/fitting.md).
DEFAULT_TRANSL_ACCEL_WEIGHT = 0.1
#: Learning-rate schedule of ``default`` and ``fast`` (StepLR: halved every 50 iterations;
#: the authors' 0.7 every 200 never decays within 100 + 150 iterations). With Adam at a
#: constant 0.05 the per-frame translation keeps moving by millimetres from one iteration to
#: the next, which the fit returns as jitter; chosen with the acceleration term on the video
#: protocol's tuning clips (``python benchmarks/video_tuning.py``).
DEFAULT_LR_STEP = 50
DEFAULT_LR_GAMMA = 0.5
#: ``StageConfig.lr_anneal`` of both stages of ``default`` and ``fast`` (issue 12; not in the
#: paper): over the last third of a stage's iterations the learning rate falls linearly
#: towards zero. At the stepped schedule's last rate (0.0125 in stage 2) Adam still moves
#: each frame's translation by millimetres per iteration about its minimum, so the returned
#: wrist jittered where the detections hold still (the video protocol's bird, a hand held
#: still: the fitted wrist's largest frame-to-frame move 0.042 hand sizes against the
#: reference's 0.028; 0.021 with both ramps). Chosen on the video, rendered and real-motion
#: tuning splits against 0.1, 0.2 and 0.5 (docs/benchmarks.md, "The learning rate's first
#: and last steps").
DEFAULT_LR_ANNEAL = 0.33
#: ``StageConfig.lr_warmup`` of both stages of ``default`` and ``fast`` (issue 12; not in the
#: paper): over the first tenth of a stage's iterations the learning rate rises linearly
#: to its value. Adam's first step moves every variable by the full rate in the sign of its
#: gradient: 5 cm along each axis for every frame's translation at 0.05, and at stage 2's
#: start, where the prior's decoded pose replaces stage 1's, that throws a large hand
#: further from its keypoints than the 2D term's robust scale (40 px), where it has little
#: pull to bring it back. Chosen on the video, rendered and real-motion tuning splits
#: against 0.05 and 0.2 (docs/benchmarks.md, "The learning rate's first and last steps").
DEFAULT_LR_WARMUP = 0.1


#: The local pose ``default`` and ``fast`` return on frames without evidence
#: (``GAP_POSES``; issue 12): SLERP between the fitted poses either side. On unseen real
#: motion the prior's own completion of a gap is worse than that; even on the recordings
#: it was trained on (real-motion training split, the protocol's simulated detector:
#: inside gaps 11.69 mm against 12.66 for the decoded pose, all frames 9.04 against 9.35;
#: rendered tuning split, occluded frames of all tracks 18.77 against 19.18;
#: docs/benchmarks.md "The pose over gaps").
DEFAULT_GAP_POSE = "slerp"


def default_stages(iterations: tuple[int, int] = DEFAULT_ITERATIONS) -> tuple[StageConfig, StageConfig]:
    """The ``default`` preset's stages: the paper's, with the measured changes of the
    module docstring."""
    s1, s2 = paper_stages(iterations)
    schedule = dict(lr_step=DEFAULT_LR_STEP, lr_gamma=DEFAULT_LR_GAMMA, lr_anneal=DEFAULT_LR_ANNEAL,
                    lr_warmup=DEFAULT_LR_WARMUP)  # both stages
    s1 = dataclasses.replace(s1, **schedule, weights=dataclasses.replace(
        s1.weights, orient=10.0, transl_accel=DEFAULT_TRANSL_ACCEL_WEIGHT))
    s2 = dataclasses.replace(s2, **schedule,
                             variables=s2.variables + ("pose_residual",),
                             weights=dataclasses.replace(s2.weights, orient=10.0, transl_smooth=5.0, prior=3.0,
                                                         transl_accel=DEFAULT_TRANSL_ACCEL_WEIGHT,
                                                         landmarks3d=DEFAULT_LANDMARKS3D_WEIGHT,
                                                         residual=DEFAULT_RESIDUAL_WEIGHT,
                                                         residual_smooth=DEFAULT_RESIDUAL_SMOOTH_WEIGHT,
                                                         orient_accel=DEFAULT_ORIENT_ACCEL_WEIGHT,
                                                         residual_accel=DEFAULT_RESIDUAL_ACCEL_WEIGHT,
                                                         pose_accel=DEFAULT_POSE_ACCEL_WEIGHT))
    return s1, s2


#: ``FitConfig.handedness_ramp`` of ``default`` and ``fast`` (issue 12; not in the paper):
#: keypoint confidence in the objective times a ramp of max(s, 1 - s) of MediaPipe's
#: handedness score s, 0 at 0.5 (the detector cannot tell the side) and 1 at 0.9. Its
#: handedness drops on hands it half sees (under the video protocol's covers, on the
#: untextured renders). Chosen on the video tuning clips and the rendered tuning split
#: (docs/benchmarks.md, "Handedness certainty"), against ramps 0.6 -> 0.9 and 0.5 -> 0.75.
DEFAULT_HANDEDNESS_RAMP = (0.5, 0.9)
#: ``FitConfig.kp2d_reference_px`` of ``default`` and ``fast`` (issue 12; not in the paper):
#: the 2D weights (0.05) hold for a hand whose keypoint box is 250 px across; a track's 2D
#: term is times (250 / its hand size in px)^2. In image pixels one weight counts for
#: little on the small hands of the shared ASL clips (55-83 px) and the renders (99-259
#: px). Chosen on the video and rendered tuning splits against 150 and 350 px
#: (docs/benchmarks.md, "The 2D weight by hand size").
DEFAULT_KP2D_REFERENCE_PX = 250.0
#: ``FitConfig.kp2d_reference_lightens`` of ``default`` and ``fast``: hands larger than
#: 250 px get the lighter 2D term too. Dropped at 4eeb950, when it let human_hand_video
#: (318 px) drift off its hand; restored once the learning-rate warmup kept Adam's first
#: step from throwing the hand. Chosen on the real-motion training split (8.95 -> 8.78 mm;
#: the rendered and video tuning splits tie; docs/benchmarks.md, "The 2D weight per hand
#: size for large hands too").
DEFAULT_KP2D_REFERENCE_LIGHTENS = True
#: ``FitConfig.init_shape_sd_m`` of ``default`` and ``fast`` (metres): the initial shape
#: from the landmarks' bone lengths corrected for their noise, under a prior for distances
#: known to about 10 mm (IK prior weight 1e-4). The IK's own shape fit lengthens the bones
#: by the landmarks' noise and fits that noise in its positions round: on the real-motion
#: training split the recorded joints' IK at its initial betas is 5.49 mm PA-MPJPE, at
#: these 3.71 (3.09 at the clean joints' own, 3.91 at the mean hand; benchmarks/init_shape.py).
#: Chosen on the three tuning splits against the IK's own fit and 5.5 mm
#: (docs/benchmarks.md, "The initial shape from noisy landmarks").
DEFAULT_INIT_SHAPE_SD_M = 0.01
#: ``FitConfig.init_ik_sweeps`` of ``default`` and ``fast``: the initial IK on a detector's
#: landmarks restarts every frame from the nearest frames with evidence either side, 6
#: sweeps. Where two or three palm joints are missing its own start can land a frame far
#: from the hand: on the real-motion training split the initial IK is 12.72 mm PA-MPJPE
#: with 3.1% of its frames above 25 mm, with these 10.01 mm and none (benchmarks/init_ik.py).
#: Chosen on the three tuning splits against the IK's own warm starts and 3 and 12 sweeps
#: (docs/benchmarks.md, "The initial IK's warm starts").
DEFAULT_INIT_IK_SWEEPS = 6
#: ``FitConfig.gap_transl_accel`` of ``default`` and ``fast`` (issue 12; not in the paper):
#: the translation acceleration weight of the root's solve over frames without evidence,
#: 30x the stages' ``DEFAULT_TRANSL_ACCEL_WEIGHT``. A heavier weight carries a hand through
#: a cover at the speed it had; in the objective it would also hold back hands seen only
#: in 2D (docs/fitting.md), so it applies only there. Chosen on the video tuning clips
#: against 0.1 (the stages'), 0.3, 1, 10 and 30 (docs/benchmarks.md, "The root over gaps").
DEFAULT_GAP_TRANSL_ACCEL = 3.0
#: ``FitConfig.gap_orient_accel`` of ``default`` and ``fast`` (issue 12; not in the paper):
#: the orientation's acceleration weight in that solve, against the stages' velocity weight
#: of 1 (``orient_smooth``), so a hand keeps turning at the rate it had into a gap for
#: about a third of a second (the square root of the ratio, in seconds) instead of turning
#: at the gap's average rate from its first frame (SLERP, the velocity term's minimiser).
#: Chosen on the three tuning splits against SLERP and 0.3 to 10, which tie on PA-MPJPE and
#: the video scores; 0.1 is the best on the real-motion split's root-aligned error in gaps
#: (a heavier weight carries the turn too far). The same fill of the local pose was worse
#: than SLERP (docs/benchmarks.md, "The rotations over gaps").
DEFAULT_GAP_ORIENT_ACCEL = 0.1
#: ``FitConfig.gap_anchor_fraction`` of ``default`` and ``fast`` (issue 12; not in the
#: paper): a frame whose summed keypoint confidence is under 0.75x its track's median gets
#: the SLERP between the stronger frames either side instead of its own fitted pose. On
#: MediaPipe's test-time-augmentation confidence these are partly covered or blurred
#: hands, where on the rendered tuning split the fit's own pose was worse than that
#: interpolation; evidence of even confidence (the real-motion protocol's) is unchanged.
#: Chosen on the rendered, video and real-motion tuning splits against 0.25, 0.5, 0.9, 1
#: and 1.25 (docs/benchmarks.md, "Weak frames over gaps").
DEFAULT_GAP_ANCHOR_FRACTION = 0.75


def preset(name: str = "default", method: str = DEFAULT_METHOD, seed: int = 0,
           iterations: tuple[int, int] | None = None) -> FitConfig:
    """A named configuration for ``method`` (fit/methods.py): ``paper`` (the paper's
    Tab. 2 weights, zero-centred shape prior and the authors' 400 + 400 iterations),
    ``default`` or ``fast`` (see the module docstring). ``iterations`` (stage 1, stage 2)
    replaces the preset's iteration counts and nothing else. The returned stages are
    exactly those that run for the method."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose from {PRESETS}")
    record = get_method(method)
    if name == "paper":
        stages, centre = paper_stages(iterations or PAPER_ITERATIONS), "zero"
    else:
        stages = default_stages(iterations or (DEFAULT_ITERATIONS if name == "default" else FAST_ITERATIONS))
        centre = "init"
    return FitConfig(stages=apply_method(stages, record), method=method, seed=seed, preset=name,
                     shape_prior_centre=centre, gap_pose="fitted" if name == "paper" else DEFAULT_GAP_POSE,
                     handedness_ramp=None if name == "paper" else DEFAULT_HANDEDNESS_RAMP,
                     kp2d_reference_px=None if name == "paper" else DEFAULT_KP2D_REFERENCE_PX,
                     kp2d_reference_lightens=name != "paper" and DEFAULT_KP2D_REFERENCE_LIGHTENS,
                     init_shape_sd_m=None if name == "paper" else DEFAULT_INIT_SHAPE_SD_M,
                     init_ik_sweeps=None if name == "paper" else DEFAULT_INIT_IK_SWEEPS,
                     solve_gap_root=name != "paper", gap_transl_accel=None if name == "paper" else DEFAULT_GAP_TRANSL_ACCEL,
                     gap_orient_accel=None if name == "paper" else DEFAULT_GAP_ORIENT_ACCEL,
                     gap_anchor_fraction=None if name == "paper" else DEFAULT_GAP_ANCHOR_FRACTION)


def without_pose_residual(config: FitConfig) -> FitConfig:
    """``config`` with the pose residual (variable, weights and the local pose's acceleration
    term, ``methods.without_residual``) removed from every stage: what runs on evidence
    without 3D landmarks, where the residual, held only by the 2D term, would move the
    fingers in depth (the synthetic protocol's 2D-only stage 2: 2.9 -> 10.6 mm PA-MPJPE
    with it, ``handmotion benchmark --quick``)."""
    return dataclasses.replace(config, stages=tuple(without_residual(s) for s in config.stages))


def config_to_dict(config: FitConfig) -> dict:
    """JSON-ready description of a config (written into every result), with the
    method's record."""
    return {**dataclasses.asdict(config), "method_record": dataclasses.asdict(get_method(config.method))}


__all__ = [
    "VARIABLES", "METHODS", "LossWeights", "StageConfig", "FitConfig", "paper_stages", "preset",
    "config_to_dict", "without_pose_residual", "PAPER_ITERATIONS", "DEFAULT_ITERATIONS", "FAST_ITERATIONS", "PRESETS", "default_stages",
]
