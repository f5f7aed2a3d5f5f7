"""Protocol 1, "real-motion": real recorded hand motion, evidence as a detector gives it.

Ground truth: the joints of the shared Leap Motion recordings
(``shared/data/real_motion/leap``) exactly as recorded, never refitted. Leap's joint 0
is the palm centre, not a wrist: it is *masked* everywhere (no wrist evidence, no wrist
in the metrics); root-aligned metrics use the middle-finger MCP as root. Left tracks
are mirrored to right hands at load (negate x), then everything is a right hand.

Each track is resampled to 30 fps (a 30-fps camera) and seen by a 1280x720 camera
placed like a webcam above a screen, looking down at the hand (``place_recording``).
The evidence (``simulate_detector``):

- 2D keypoints: the projected joints plus Gaussian pixel noise; ``joint_dropout`` of
  the keypoints get confidence 0 (their values stay, as a detector still outputs them);
- MediaPipe-like world landmarks: camera-aligned axes, origin at the hand's centroid,
  metres, noise with an independent part and a temporally correlated part (a
  Gaussian-smoothed random signal of correlation time ``landmark_corr_s``);
- gaps of ``gap_s`` seconds without any detection (confidence 0, no landmarks).

The per-frame initialisation is the product's own path (``hm.fit``: landmarks -> IK,
translation from the 2D keypoints, fit/init.py), never ground truth plus noise.

Rows (``ROWS``): raw landmarks, their linear interpolation over gaps, the fit's methods
(per-frame IK, SLERP, no prior, PCA, GMM, stage 1, stage 2), stage 2 with the prior's
own pose in the gaps (``PRIOR_GAPS_ROW``) and the IK floor (the
clean recorded joints through IK: what the built-in hand can represent). Metrics:
PA-MPJPE on all frames and inside the gaps, RA-ACC (mm/frame^2), and per-finger
flexion correlation with the ground truth (``finger_flexion``).

Recordings: ``LEAP_VALIDATION_RECORDINGS`` (never seen by the shipped prior) are the
reporting split; the others (the prior's training data) are the tuning split.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

from handmotion.constants import EVAL_SEED_BASE, MAX_GAP_S, PRIOR_FPS
from handmotion.evaluate.metrics import evaluate_motion, finite_or_none
from handmotion.evaluate.protocols import RECORDED_ROOT
from handmotion.evaluate.rows import pooled_joint_metrics
from handmotion.geometry.camera import default_intrinsics, project_points
from handmotion.geometry.rotations import axis_angle_to_rotmat
from handmotion.hand.joints import OPENPOSE_JOINT_NAMES
from handmotion.observe.observations import Observations

log = logging.getLogger(__name__)

#: Root of the root-aligned metrics (Leap's joint 0 is the palm centre, not the wrist).
ROOT = RECORDED_ROOT
#: The masked joint: Leap's palm centre sits where the model's wrist would be compared.
MASKED_JOINT = OPENPOSE_JOINT_NAMES.index("wrist")
#: Frame rate of the simulated camera (the prior's rate).
CAMERA_FPS = PRIOR_FPS
#: (row, label) in table order. Rows that are ``hm.fit`` methods carry the method's name.
ROWS: tuple[tuple[str, str], ...] = (
    ("landmarks", "raw landmarks (detected frames)"),
    ("interpolation", "landmarks + linear interpolation over gaps"),
    ("per-frame", "per-frame IK (detected frames)"),
    ("slerp", "+ SLERP over gaps"),
    ("no-prior", "no prior (pose smoothness)"),
    ("pca", "PCA prior"),
    ("gmm", "GMM prior"),
    ("stage1", "stage 1 (orient, transl, shape)"),
    ("hmp", "stage 2 (HMP)"),
    ("hmp-prior-gaps", "stage 2 (HMP), the prior's pose in gaps (the paper's)"),
    ("ik-floor", "IK floor (clean recorded joints through IK)"),
)
#: Stage 2 with the local pose of the frames without evidence as the prior decodes it
#: (``FitConfig.gap_pose`` "fitted", the paper's) instead of the preset's SLERP.
PRIOR_GAPS_ROW = "hmp-prior-gaps"
#: Rows that fit a method with other FitConfig fields than its preset's: row -> (method, fields).
CONFIG_ROWS: dict[str, tuple[str, dict[str, Any]]] = {PRIOR_GAPS_ROW: ("hmp", {"gap_pose": "fitted"})}
#: Rows that fit the local pose (the fixed-point test applies to them).
POSE_FIT_ROWS: tuple[str, ...] = ("no-prior", "pca", "gmm", "hmp")
#: Rows with no answer on frames without a detection: evaluated on detected frames only.
DETECTED_ONLY_ROWS: tuple[str, ...] = ("landmarks", "per-frame")
#: Seeds of the protocol's simulations start here (distinct from the other protocols').
SEED_BASE = 2 * EVAL_SEED_BASE
#: Finger chains (OpenPose indices) whose interior joints' bend angles make a finger's flexion.
FINGER_CHAINS: dict[str, tuple[int, ...]] = {
    "thumb": (1, 2, 3, 4), "index": (5, 6, 7, 8), "middle": (9, 10, 11, 12), "ring": (13, 14, 15, 16),
    "pinky": (17, 18, 19, 20),
}


@dataclass(frozen=True)
class DetectorSim:
    """What the simulated detector gets wrong (units in the names)."""

    image_size: tuple[int, int] = (1280, 720)
    hfov_deg: float = 60.0
    distance_m: tuple[float, float] = (0.35, 0.6)  # camera to the hand's centroid
    pitch_deg: float = 40.0  # the camera looks down at the hand by this much
    jitter_deg: float = 20.0  # SD of a random rotation of the view (per track)
    kp_noise_px: float = 3.0  # Gaussian 2D noise per axis
    joint_dropout: float = 0.1  # fraction of keypoints with confidence 0
    landmark_noise_m: float = 0.004  # independent landmark noise per axis (SD)
    landmark_corr_noise_m: float = 0.007  # temporally correlated landmark noise per axis (SD)
    landmark_corr_s: float = 0.25  # its correlation time (Gaussian kernel SD, seconds)
    gap_s: tuple[float, float] = (0.5, MAX_GAP_S)  # length of each gap without detection
    seconds_per_gap: float = 4.0  # one gap per this many seconds of track (at least one)


#: Perfect evidence (the fixed point): exact keypoints and landmarks, no dropout, no gap.
EXACT = DetectorSim(kp_noise_px=0.0, joint_dropout=0.0, landmark_noise_m=0.0, landmark_corr_noise_m=0.0,
                    seconds_per_gap=math.inf)


@dataclass
class RealSequence:
    """One evaluation track: ``observations`` (right hand, camera frame); ``gt_joints``
    (T, 21, 3) the recorded joints in the camera frame, metres; ``joint_mask`` (T, 21)
    joints with ground truth (joint 0 never); ``gap`` (T,) frames inside a simulated gap."""

    name: str
    observations: Observations
    gt_joints: torch.Tensor
    joint_mask: torch.Tensor
    gap: torch.Tensor


# ------------------------------------------------------------------ recordings and evidence


def load_recording(path: str | Path, max_seconds: float | None = None):
    """A Leap track as a right-hand JointTrajectory at ``CAMERA_FPS`` (left tracks mirrored),
    cropped to its first ``max_seconds`` (None: whole)."""
    from handmotion.motion.datasets.trajectories import load_joint_trajectory, mirror_trajectory, resample_trajectory

    traj = load_joint_trajectory(path)
    if traj.side == "left":
        traj = mirror_trajectory(traj)
    traj = resample_trajectory(traj, CAMERA_FPS)
    if max_seconds is not None:
        keep = (traj.timestamps - traj.timestamps[0]) <= max_seconds + 1e-9
        traj = dataclasses.replace(traj, joints=traj.joints[keep], timestamps=traj.timestamps[keep],
                                   joint_mask=traj.joint_mask[keep])
    return traj


def place_recording(joints: torch.Tensor, mask: torch.Tensor, rng: np.random.Generator, sim: DetectorSim) -> tuple[torch.Tensor, torch.Tensor]:
    """Carry Leap-frame joints (T, 21, 3) into a camera's frame: camera in front of the
    user (camera x = -Leap x, y = -Leap y, z = Leap z), pitched down by ``pitch_deg``,
    turned by a random rotation, the track's mean centroid at a random distance and near
    the image centre. Returns camera-frame joints (T, 21, 3) and K (3, 3)."""
    dtype = torch.float64
    base = torch.diag(torch.tensor([-1.0, -1.0, 1.0], dtype=dtype))
    p = math.radians(sim.pitch_deg)
    pitch = torch.tensor([[1.0, 0.0, 0.0], [0.0, math.cos(p), -math.sin(p)], [0.0, math.sin(p), math.cos(p)]], dtype=dtype)
    jitter = axis_angle_to_rotmat(torch.from_numpy(rng.normal(size=3) * math.radians(sim.jitter_deg)))
    R = jitter @ pitch @ base
    w = mask[..., None].to(dtype)
    centroid = ((joints * w).sum((0, 1)) / w.sum((0, 1)).clamp(min=1)).to(dtype)
    width, height = sim.image_size
    K = default_intrinsics(width, height, sim.hfov_deg)
    depth = rng.uniform(*sim.distance_m)
    u, v = width * rng.uniform(0.4, 0.6), height * rng.uniform(0.4, 0.6)
    centre = torch.tensor([(u - K[0, 2]) / K[0, 0] * depth, (v - K[1, 2]) / K[1, 1] * depth, depth], dtype=dtype)
    return (joints.to(dtype) - centroid) @ R.T + centre, K


def _correlated_noise(T: int, fps: float, corr_s: float, sd: float, shape: tuple[int, ...], rng: np.random.Generator) -> np.ndarray:
    """(T, *shape) Gaussian noise of standard deviation ``sd``, smoothed in time by a
    Gaussian kernel of SD ``corr_s`` seconds (renormalised to keep ``sd``)."""
    if sd == 0.0:
        return np.zeros((T, *shape))
    s = max(corr_s * fps, 1e-6)
    half = int(math.ceil(3 * s))
    k = np.exp(-0.5 * (np.arange(-half, half + 1) / s) ** 2)
    k /= np.sqrt((k**2).sum())
    white = rng.normal(size=(T + 2 * half, int(np.prod(shape))))
    smooth = np.stack([np.convolve(white[:, i], k, mode="valid") for i in range(white.shape[1])], -1)
    return sd * smooth.reshape(T, *shape)


def _gaps(T: int, fps: float, rng: np.random.Generator, sim: DetectorSim) -> np.ndarray:
    """(T,) bool frames inside a gap: ``ceil(duration / seconds_per_gap)`` gaps of
    ``gap_s`` seconds (at most half the track), never touching the first or last frame."""
    gap = np.zeros(T, dtype=bool)
    if not math.isfinite(sim.seconds_per_gap):
        return gap
    duration = (T - 1) / fps
    for _ in range(max(1, math.ceil(duration / sim.seconds_per_gap))):
        n = int(round(min(rng.uniform(*sim.gap_s), 0.5 * duration) * fps))
        if n < 1 or T - n - 1 < 1:
            continue
        start = int(rng.integers(1, T - n))
        gap[start : start + n] = True
    return gap


def simulate_detector(joints_cam: torch.Tensor, mask: torch.Tensor, K: torch.Tensor, rng: np.random.Generator,
                      sim: DetectorSim, fps: float = CAMERA_FPS) -> tuple[Observations, np.ndarray]:
    """The detector's evidence for camera-frame joints (T, 21, 3) metres (module
    docstring). Joints outside ``mask`` (T, 21) get confidence 0. Returns the
    Observations (right hand) and the gap mask (T,)."""
    joints = joints_cam.detach().cpu().numpy().astype(np.float64)
    T = joints.shape[0]
    kp = project_points(torch.from_numpy(joints), K).numpy() + rng.normal(scale=max(sim.kp_noise_px, 0.0), size=(T, 21, 2))
    m = mask.cpu().numpy()
    centroid = (joints * m[..., None]).sum(1, keepdims=True) / np.maximum(m.sum(1), 1)[:, None, None]
    landmarks = (joints - centroid + rng.normal(scale=sim.landmark_noise_m, size=joints.shape)
                 + _correlated_noise(T, fps, sim.landmark_corr_s, sim.landmark_corr_noise_m, (21, 3), rng))
    gap = _gaps(T, fps, rng, sim)
    present = ~gap
    exact = sim.kp_noise_px == 0 and sim.joint_dropout == 0
    conf = np.ones((T, 21)) if exact else np.clip(rng.normal(0.9, 0.05, size=(T, 21)), 0.0, 1.0)
    conf[rng.random((T, 21)) < sim.joint_dropout] = 0.0
    conf[~m] = 0.0
    conf[gap] = 0.0
    kp[gap] = 0.0
    landmarks[gap] = 0.0
    obs = Observations(
        keypoints2d_px=kp, confidence=conf, present=present, image_size=sim.image_size, K=K.numpy(), fps=fps,
        timestamps=np.arange(T) / fps, side="right", landmarks3d=landmarks,
        meta={"simulated": "real-motion", "detector_sim": dataclasses.asdict(sim)},
    )
    return obs, gap


def real_sequences(folder: str | Path, names: Sequence[str], seed: int = 0, sim: DetectorSim = DetectorSim(),
                   max_seconds: float | None = None) -> list[RealSequence]:
    """The protocol's tracks: each recording ``folder/<name>.npz`` placed and observed with
    seed ``SEED_BASE + 1000 seed + k`` (k: its index in ``names``). Raises
    FileNotFoundError naming the missing recordings."""
    folder = Path(folder)
    missing = [n for n in names if not (folder / f"{n}.npz").is_file()]
    if missing:
        raise FileNotFoundError(f"real-motion recordings {missing} not found in {folder} (set HANDMOTION_SHARED_DATA)")
    out = []
    for k, name in enumerate(names):
        rng = np.random.default_rng(SEED_BASE + 1000 * seed + k)
        traj = load_recording(folder / f"{name}.npz", max_seconds)
        joints_cam, K = place_recording(traj.joints, traj.joint_mask, rng, sim)
        obs, gap = simulate_detector(joints_cam, traj.joint_mask, K, rng, sim)
        out.append(RealSequence(name=name, observations=obs.replace(track_id=k), gt_joints=joints_cam,
                                joint_mask=traj.joint_mask.clone(), gap=torch.from_numpy(gap)))
    return out


# ------------------------------------------------------------------ rows


def interpolate_landmarks(obs: Observations) -> torch.Tensor:
    """(T, 21, 3) the landmarks, linearly interpolated per joint over the frames without
    a detection (held at the ends)."""
    t = obs.timestamps
    lm = np.asarray(obs.landmarks3d, dtype=np.float64).copy()
    idx = np.flatnonzero(obs.present)
    flat = lm.reshape(len(t), -1)
    for j in range(flat.shape[1]):
        flat[:, j] = np.interp(t, t[idx], flat[idx, j])
    return torch.from_numpy(flat.reshape(lm.shape))


def ik_floor(seq: RealSequence, model, betas: torch.Tensor | None = None) -> torch.Tensor:
    """(T, 21, 3) the clean recorded joints through IK (what the hand model can represent),
    metres; ``betas`` (K,) holds the shape fixed (None: fitted to the joints)."""
    from handmotion.motion.ik import fit_ik

    result = fit_ik(seq.gt_joints, model, joint_weights=seq.joint_mask.to(torch.float64), betas=betas, fps=CAMERA_FPS)
    with torch.no_grad():
        return result.motion.joints(model).to(torch.float64)


def predict(row: str, seq: RealSequence, model, preset: str, priors: dict[str, Any], seed: int = 0) -> tuple[torch.Tensor, dict[str, Any]]:
    """(T, 21, 3) joints of one row on one track, and what ran (``fit_config`` for fits)."""
    if row == "landmarks":
        return torch.tensor(np.asarray(seq.observations.landmarks3d, dtype=np.float64)), {}
    if row == "interpolation":
        return interpolate_landmarks(seq.observations), {}
    if row == "ik-floor":
        return ik_floor(seq, model), {}
    from handmotion.fit import fit, preset as fit_preset

    method, fields = CONFIG_ROWS.get(row, (row, {}))
    config = dataclasses.replace(fit_preset(preset, method=method, seed=seed), **fields)
    result = fit(seq.observations, prior=priors.get(method), config=config, model=model)
    with torch.no_grad():
        joints = result.motion.joints(model).to(torch.float64)
    return joints, {"init_present": result.init.present, "stages": {s.name: s.final for s in result.stages}}


def finger_flexion(joints: torch.Tensor) -> torch.Tensor:
    """(T, 5) flexion per finger (thumb..pinky), radians: the sum of the bend angles at
    the interior joints of its chain that need no wrist (thumb MCP, IP; finger PIP, DIP)."""
    out = []
    for chain in FINGER_CHAINS.values():
        p = joints[:, list(chain)]
        bones = p[:, 1:] - p[:, :-1]
        a, b = bones[:, :-1], bones[:, 1:]
        cos = (a * b).sum(-1) / (a.norm(dim=-1) * b.norm(dim=-1)).clamp(min=1e-12)
        out.append(torch.arccos(cos.clamp(-1.0, 1.0)).sum(-1))
    return torch.stack(out, -1)


def _pearson(x: torch.Tensor, y: torch.Tensor) -> float:
    x, y = x - x.mean(), y - y.mean()
    den = float(x.norm() * y.norm())
    return float((x * y).sum()) / den if den > 0 else float("nan")


def pooled_acceleration_error(preds: list[torch.Tensor], seqs: Sequence[RealSequence], masks: list[torch.Tensor]) -> float:
    """RA-ACC (mm/frame^2) of (T, 21, 3) predictions on the frames of ``masks`` (T,),
    pooled over the tracks by their number of accelerations; NaN if none."""
    num = den = 0.0
    for p, s, m in zip(preds, seqs, masks):
        n = int(m.sum()) - 2
        if n > 0:
            num += n * evaluate_motion(p, s.gt_joints, mask=m, joint_mask=s.joint_mask, root=ROOT)["RA-ACC"]
            den += n
    return num / den if den else float("nan")


def still_hand_acceleration(seqs: Sequence[RealSequence], masks: list[torch.Tensor] | None = None) -> float:
    """RA-ACC (mm/frame^2) of a hand held still, on every frame or on the frames of
    ``masks`` (T,) per track: each track's recorded joints replaced by their mean
    root-relative pose carried along the recorded root, so that its root-relative
    acceleration is zero and the score is the recorded motion's own (the Leap tracker's
    jitter included). A fit whose jitter were none at all, but that did not follow the
    recorded accelerations, scores this."""
    preds = []
    for s in seqs:
        jm = s.joint_mask[..., None].to(s.gt_joints.dtype)
        rel = s.gt_joints - s.gt_joints[:, ROOT:ROOT + 1]
        mean = (rel * jm).sum(0) / jm.sum(0).clamp(min=1.0)
        preds.append(s.gt_joints[:, ROOT:ROOT + 1] + mean)
    if masks is None:
        masks = [torch.ones(s.gt_joints.shape[0], dtype=torch.bool) for s in seqs]
    return pooled_acceleration_error(preds, seqs, masks)


def pooled_joint_error(preds: list[torch.Tensor], seqs: Sequence[RealSequence], masks: list[torch.Tensor],
                       metric: str = "PA-MPJPE") -> float:
    """``metric`` of ``evaluate_motion`` (mm; RA metrics rooted at ``ROOT``) of (T, 21, 3)
    predictions on the frames of ``masks`` (T,) and the tracks' recorded joints, pooled
    over every scored joint (``rows.pooled_joint_metrics``); NaN if none."""
    return pooled_joint_metrics(preds, [s.gt_joints for s in seqs], masks, [s.joint_mask for s in seqs], root=ROOT)[metric]


def _metrics(preds: list[torch.Tensor], seqs: Sequence[RealSequence], masks: list[torch.Tensor]) -> dict[str, float]:
    """Pooled PA-MPJPE (all evaluated frames, inside gaps), RA-ACC and flexion correlations."""
    out: dict[str, float] = {
        "PA-MPJPE": pooled_joint_error(preds, seqs, masks),
        "PA-MPJPE gaps": pooled_joint_error(preds, seqs, [m & s.gap for m, s in zip(masks, seqs)]),
    }
    out["RA-ACC"] = pooled_acceleration_error(preds, seqs, masks)
    flex_p = torch.cat([finger_flexion(p)[m] for p, m in zip(preds, masks)])
    flex_g = torch.cat([finger_flexion(s.gt_joints)[m] for s, m in zip(seqs, masks)])
    for i, finger in enumerate(FINGER_CHAINS):
        out[f"flexion r {finger}"] = _pearson(flex_p[:, i], flex_g[:, i])
    return out


def evaluate_rows(seqs: Sequence[RealSequence], rows: Sequence[str], model, preset: str = "default",
                  priors: dict[str, Any] | None = None, seed: int = 0, progress: bool = False) -> dict[str, dict[str, Any]]:
    """Every row on every track, metrics pooled over the tracks' evaluated entries.

    Returns per row ``{"label", "metrics", "per_sequence", "seconds"}``; rows in
    ``DETECTED_ONLY_ROWS`` are evaluated on detected frames only (no gap number).
    """
    from tqdm.auto import tqdm

    labels = dict(ROWS)
    unknown = [r for r in rows if r not in labels]
    if unknown:
        raise ValueError(f"unknown real-motion rows {unknown}; choose from {tuple(labels)}")
    out: dict[str, dict[str, Any]] = {}
    bar = tqdm(total=len(rows) * len(seqs), desc="real-motion", disable=not progress)
    for row in rows:
        preds, masks, per_sequence, seconds = [], [], [], 0.0
        for s in seqs:
            bar.set_postfix_str(f"{row} {s.name}")
            t0 = time.perf_counter()
            joints, info = predict(row, s, model, preset, priors or {}, seed)
            dt = time.perf_counter() - t0
            mask = torch.ones(joints.shape[0], dtype=torch.bool)
            if row in DETECTED_ONLY_ROWS:
                mask &= torch.tensor(np.asarray(s.observations.present))
            if "init_present" in info and row == "per-frame":
                mask &= info["init_present"]
            preds.append(joints)
            masks.append(mask)
            seconds += dt
            per_sequence.append({"sequence": s.name, "seconds": dt, "frames": int(mask.sum()),
                                 **finite_or_none(_metrics([joints], [s], [mask])), "stages": info.get("stages", {})})
            bar.update(1)
        out[row] = {"label": labels[row], "metrics": finite_or_none(_metrics(preds, seqs, masks)), "per_sequence": per_sequence,
                    "seconds": seconds}
    bar.close()
    return out


# ------------------------------------------------------------------ targets, report, runner


@dataclass(frozen=True)
class RealMotionSettings:
    """Sizes of one run: the recordings, a crop (seconds, None: whole), the fit preset, the rows."""

    recordings: tuple[str, ...] | None  # None: LEAP_VALIDATION_RECORDINGS (the reporting split)
    max_seconds: float | None
    fit_preset: str
    rows: tuple[str, ...] = tuple(r for r, _ in ROWS)


#: ``--quick``: 2 s of one validation recording, the ``fast`` preset (what the test suite runs).
QUICK = RealMotionSettings(recordings=("pinch__right_31",), max_seconds=2.0, fit_preset="fast",
                           rows=("landmarks", "interpolation", "per-frame", "slerp", "hmp", "ik-floor"))
#: The full run of docs/benchmarks.md: every validation recording, whole, the ``default`` preset.
FULL = RealMotionSettings(recordings=None, max_seconds=None, fit_preset="default")


def check_targets(rows: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """Issue 12's targets for stage 2 (``hmp``): PA-MPJPE <= 2x the IK floor and <= 0.8x
    the raw landmarks; inside gaps <= 0.85x linear interpolation; RA-ACC <= per-frame / 5;
    the lowest PA-MPJPE of the rows (the IK floor aside). ``reached`` is None where a row
    is missing. ``ratio``: stage 2's value over the threshold (<= 1 reached)."""
    def metric(row: str, key: str) -> float | None:
        v = rows.get(row, {}).get("metrics", {}).get(key)
        return v if v is not None and math.isfinite(v) else None

    hmp_pa, hmp_gap, hmp_acc = metric("hmp", "PA-MPJPE"), metric("hmp", "PA-MPJPE gaps"), metric("hmp", "RA-ACC")
    others = [metric(r, "PA-MPJPE") for r in rows if r not in ("hmp", "ik-floor")]
    best = min((v for v in others if v is not None), default=None)
    specs = [
        ("PA-MPJPE <= 2 x IK floor", hmp_pa, 2.0, metric("ik-floor", "PA-MPJPE")),
        ("PA-MPJPE <= 0.8 x raw landmarks", hmp_pa, 0.8, metric("landmarks", "PA-MPJPE")),
        ("gap PA-MPJPE <= 0.85 x interpolation", hmp_gap, 0.85, metric("interpolation", "PA-MPJPE gaps")),
        ("RA-ACC <= per-frame / 5", hmp_acc, 0.2, metric("per-frame", "RA-ACC")),
        ("PA-MPJPE the best row", hmp_pa, 1.0, best),
    ]
    out = []
    for target, value, factor, ref in specs:
        threshold = None if ref is None else factor * ref
        ok = None if value is None or threshold is None else value <= threshold
        out.append({"target": target, "value": value, "threshold": threshold, "reached": ok,
                    "ratio": None if ok is None or threshold == 0 else value / threshold})
    return out


#: Table columns: (metric key, header, format).
COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("PA-MPJPE", "PA-MPJPE (mm)", "{:.2f}"),
    ("PA-MPJPE gaps", "in gaps (mm)", "{:.2f}"),
    ("RA-ACC", "RA-ACC (mm/frame²)", "{:.2f}"),
) + tuple((f"flexion r {f}", f"flex r {f}", "{:.2f}") for f in FINGER_CHAINS)


def render_markdown(report: dict[str, Any]) -> str:
    """The protocol's markdown page from its JSON-ready report."""
    from handmotion.evaluate.tables import Column, markdown_table

    s = report["settings"]
    seqs = report["sequences"]
    lines = [
        "# Real-motion protocol (issue 12, protocol 1)", "",
        f"Command: `{report['command']}` (seed {report['seed']}, fit preset `{s['fit_preset']}`, "
        f"{report['machine']}, {report['seconds']:.0f} s).", "",
        f"Reporting split ({report['split']}): {', '.join(q['name'] for q in seqs)}; "
        f"{sum(q['frames'] for q in seqs)} frames at 30 fps, {sum(q['gap_frames'] for q in seqs)} inside gaps.", "",
    ]
    cols = [Column(k, h, f) for k, h, f in COLUMNS]
    table = [{"label": r["label"], **r["metrics"]} for r in report["rows"].values()]
    lines += [markdown_table(table, cols), ""]
    lines += ["| target (stage 2) | value | threshold | reached |", "| --- | ---: | ---: | --- |"]
    fmt = lambda v: "-" if v is None else f"{v:.2f}"  # noqa: E731
    for t in report["targets"]:
        lines.append(f"| {t['target']} | {fmt(t['value'])} | {fmt(t['threshold'])} | "
                     f"{ {True: 'yes', False: '**no**', None: 'n/a'}[t['reached']] } |")
    if report.get("still_hand_ra_acc") is not None:
        lines += ["", f"RA-ACC of a hand held still (each track's mean root-relative recorded pose carried along "
                      f"its recorded root: no root-relative acceleration, so the score is the recorded motion's own "
                      f"acceleration, the tracker's jitter included): {report['still_hand_ra_acc']:.2f} mm/frame². "
                      f"A fit scores less only where it follows the recorded accelerations."]
    lines += ["", "Ground truth: the recorded Leap joints (palm-centre joint 0 masked; RA metrics rooted at the "
              "middle-finger MCP). Raw landmarks and per-frame IK have no answer in gaps: evaluated on detected "
              "frames only. Flexion r: Pearson correlation of per-finger flexion (sum of the bend angles at the "
              "joints that need no wrist) with the ground truth, pooled over frames.", ""]
    return "\n".join(lines)


def run_real_motion(quick: bool = False, out_dir: str | Path | None = None, seed: int = 0, progress: bool = True, *,
                    settings: RealMotionSettings | None = None, sim: DetectorSim = DetectorSim(),
                    data_root: str | Path | None = None, priors: dict[str, Any] | None = None) -> dict[str, Any]:
    """Run protocol 1 and (with ``out_dir``) write ``real_motion.md`` and ``real_motion.json``.

    Raises FileNotFoundError when the shared recordings are absent.
    """
    import platform

    from handmotion.runtime import shared_data_root
    from handmotion.evaluate.tables import write_results
    from handmotion.hand import load_hand_model
    from handmotion.motion.datasets.trajectories import LEAP_VALIDATION_RECORDINGS

    settings = settings or (QUICK if quick else FULL)
    names = settings.recordings or LEAP_VALIDATION_RECORDINGS
    split = "validation: never seen by the shipped prior" if set(names) <= set(LEAP_VALIDATION_RECORDINGS) else \
        "includes training recordings of the shipped prior"
    t0 = time.perf_counter()
    model = load_hand_model("openhand", side="right")
    seqs = real_sequences(shared_data_root(data_root) / "real_motion" / "leap", names, seed, sim, settings.max_seconds)
    rows = evaluate_rows(seqs, settings.rows, model, settings.fit_preset, priors, seed, progress)
    still = still_hand_acceleration(seqs)
    report = {
        "what": "handmotion real-motion protocol (issue 12)",
        "command": f"handmotion benchmark --protocol real-motion{' --quick' if settings is QUICK else ''}"
                   f"{'' if settings in (QUICK, FULL) else ' (custom settings)'}",
        "seed": seed, "split": split, "settings": dataclasses.asdict(settings), "detector_sim": dataclasses.asdict(sim),
        "machine": f"{platform.machine()}, {torch.get_num_threads()} torch threads",
        "sequences": [{"name": s.name, "frames": int(s.gt_joints.shape[0]), "gap_frames": int(s.gap.sum())} for s in seqs],
        "rows": rows, "targets": check_targets(rows), "still_hand_ra_acc": still if math.isfinite(still) else None,
        "units": {"PA-MPJPE": "mm", "PA-MPJPE gaps": "mm", "RA-ACC": "mm/frame^2", "flexion r": "Pearson r"},
    }
    report["seconds"] = time.perf_counter() - t0
    if out_dir is not None:
        write_results(out_dir, "real_motion", render_markdown(report), report)
    return report
