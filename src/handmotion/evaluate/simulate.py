"""Synthetic evidence with known ground truth: the benchmark's and the demo's protocol.

A hand motion (hand-centred, e.g. from motion/synth.py or a real recording's IK) is
placed in front of a static camera, its 21 joints are projected, and the evidence a
real front end would produce is simulated:

- 2D keypoints with detector-like noise: Gaussian pixel noise plus occasional
  outliers (MediaPipe's 2D error on real hands is a few pixels at 640x480);
- per-frame initial estimates corrupted the way a per-frame regressor errs: per-frame
  (jittery) pose and orientation noise, a per-sequence depth/scale error plus
  per-frame depth jitter, and a shape error;
- occlusion: random joint dropout, short gaps, long gaps of 0.5-2 s (like the
  paper's HO3D-OCC subset), and stretches of low confidence.

Frames inside a gap have no detection: confidence 0, no initial estimate.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import torch

from handmotion.geometry.camera import default_intrinsics, project_points
from handmotion.geometry.checks import check_shape
from handmotion.geometry.rotations import axis_angle_to_rotmat, rotmat_to_axis_angle
from handmotion.motion.motion import HandMotion
from handmotion.observe.observations import Observations


@dataclass(frozen=True)
class SimConfig:
    """Camera, noise and occlusion settings of the simulation (units in the names)."""

    image_size: tuple[int, int] = (640, 480)
    hfov_deg: float = 60.0
    distance_m: tuple[float, float] = (0.30, 0.80)  # hand-camera distance range
    kp_noise_px: float = 2.0  # Gaussian noise of detected 2D keypoints (per axis)
    outlier_prob: float = 0.01  # fraction of keypoints replaced by a gross error
    outlier_px: float = 40.0  # scale of gross errors
    init_pose_noise_deg: float = 8.0  # per-frame noise on each local joint rotation
    init_orient_noise_deg: float = 6.0  # per-frame noise on the global orientation
    init_depth_bias: float = 0.08  # per-sequence relative depth error (SD)
    init_depth_jitter: float = 0.02  # per-frame relative depth error (SD)
    init_xy_jitter_m: float = 0.004  # per-frame lateral translation error (SD)
    init_betas_noise: float = 0.5  # SD of the initial shape error
    joint_dropout: float = 0.05  # probability that one keypoint is missing
    short_gaps_per_10s: float = 3.0  # gaps of 2-8 frames
    long_gaps_per_10s: float = 0.0  # gaps of long_gap_s
    long_gap_s: tuple[float, float] = (0.5, 2.0)
    low_conf_stretches_per_10s: float = 1.0  # stretches (0.3-1 s) where confidence drops to 0.2-0.5
    missing_fraction: float | None = None  # if set: gaps are added until this fraction of frames is missing


#: The occlusion-heavy setting: long gaps like the paper's HO3D-OCC subset.
OCCLUSION_HEAVY = SimConfig(long_gaps_per_10s=3.0, short_gaps_per_10s=3.0, joint_dropout=0.15, low_conf_stretches_per_10s=2.0)


@dataclass(frozen=True)
class Simulated:
    """One simulated track: the observations, the ground-truth motion in the camera
    frame, its joints (T, 21, 3) metres, and the visibility mask (T,) of frames."""

    observations: Observations
    motion_cam: HandMotion
    joints_cam: torch.Tensor
    present: np.ndarray


def place_in_camera(motion: HandMotion, model, rng: np.random.Generator, config: SimConfig) -> HandMotion:
    """Put a hand-centred right-hand motion in front of the camera: the palm roughly
    facing the camera (a random tilt of up to 35 degrees), the wrist at a random
    distance in ``config.distance_m`` and within the central part of the image.
    ``meta["K"]`` holds the intrinsics and ``meta["T_cam_world"]`` (4x4) the rigid map
    from the motion's frame to the camera's."""
    dtype = torch.float64
    m = motion.to(dtype)
    # Rest hand: fingers -x, palm -y, thumb +z. Turn it so the palm faces the camera
    # (normal -z_cam) with the fingers up the image (-y_cam): x->y, y->z, z->x.
    base = torch.tensor([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], dtype=dtype)
    tilt = axis_angle_to_rotmat(torch.from_numpy(rng.normal(size=3) * math.radians(20.0)).clamp(-0.6, 0.6))
    R_cam = tilt @ base
    orient = rotmat_to_axis_angle(R_cam @ axis_angle_to_rotmat(m.global_orient))
    w, h = config.image_size
    K = default_intrinsics(w, h, config.hfov_deg)
    depth = rng.uniform(*config.distance_m)
    # wrist below the image centre so the fingers stay in view
    u = w * rng.uniform(0.4, 0.6)
    v = h * rng.uniform(0.6, 0.75)
    centre = torch.tensor([(u - K[0, 2]) / K[0, 0] * depth, (v - K[1, 2]) / K[1, 1] * depth, depth], dtype=dtype)
    # Rotating the whole hand about the camera origin moves the root joint J0 too.
    j0 = model.rest_joints(m.betas.to(dtype))[0].to(dtype)
    wrist = (R_cam @ (m.transl - m.transl.mean(0) + j0).T).T
    transl = wrist + centre - j0
    # the rigid map of the whole scene: x_cam = R_cam x + t (carries any other point, e.g. recorded joints)
    T_cam_world = torch.eye(4, dtype=dtype)
    T_cam_world[:3, :3] = R_cam
    T_cam_world[:3, 3] = centre - R_cam @ m.transl.mean(0)
    return m.replace(global_orient=orient, transl=transl, meta={**m.meta, "K": K.tolist(), "T_cam_world": T_cam_world.tolist()})


def _gap_mask(T: int, fps: float, rng: np.random.Generator, config: SimConfig) -> np.ndarray:
    present = np.ones(T, dtype=bool)
    per = T / fps / 10.0

    def add_gaps(rate: float, lo: int, hi: int) -> None:
        for _ in range(rng.poisson(rate * per)):
            n = int(rng.integers(lo, hi + 1))
            s = int(rng.integers(0, max(1, T - n)))
            present[s : s + n] = False

    add_gaps(config.short_gaps_per_10s, 2, 8)
    add_gaps(config.long_gaps_per_10s, int(config.long_gap_s[0] * fps), int(config.long_gap_s[1] * fps))
    if config.missing_fraction is not None:
        while (~present).mean() < config.missing_fraction:
            n = int(rng.integers(3, max(4, int(0.5 * fps))))
            s = int(rng.integers(0, max(1, T - n)))
            present[s : s + n] = False
    present[0] = present[0] or not present.any()
    return present


def simulate(motion: HandMotion, model, seed: int, config: SimConfig = SimConfig()) -> Simulated:
    """Simulate the evidence for a right-hand ``motion`` (see module docstring)."""
    rng = np.random.default_rng(seed)
    m = place_in_camera(motion, model, rng, config)
    with torch.no_grad():
        joints = m.joints(model).to(torch.float64)
    obs = simulate_evidence(m, joints, torch.tensor(m.meta["K"], dtype=torch.float64), rng, config, seed)
    return Simulated(observations=obs, motion_cam=m, joints_cam=joints, present=np.asarray(obs.present).copy())


def simulate_evidence(
    motion_cam: HandMotion, joints_cam: torch.Tensor, K: torch.Tensor, rng: np.random.Generator,
    config: SimConfig = SimConfig(), seed: int | None = None,
) -> Observations:
    """The evidence (module docstring) for a right-hand motion already in the camera frame.

    ``joints_cam`` (T, 21, 3) metres are the joints whose projections are "detected"
    (a dataset's ground-truth joints, or the model's); ``K`` (3, 3) the intrinsics;
    ``config.image_size`` the image size. The initial estimates corrupt ``motion_cam``'s
    parameters. ``seed`` is only recorded in ``meta``.
    """
    m = motion_cam.to(torch.float64)
    T, fps = m.num_frames, m.fps
    joints = joints_cam.to(torch.float64)
    check_shape(joints, (T, 21, 3), "joints_cam")
    K = torch.as_tensor(K, dtype=torch.float64)
    kp_true = project_points(joints, K).numpy()
    kp = kp_true + rng.normal(scale=config.kp_noise_px, size=kp_true.shape)
    outlier = rng.random(kp.shape[:2]) < config.outlier_prob
    kp[outlier] += rng.normal(scale=config.outlier_px, size=(int(outlier.sum()), 2))

    present = _gap_mask(T, fps, rng, config)
    conf = np.clip(rng.normal(0.9, 0.05, size=(T, 21)), 0.0, 1.0)
    conf[rng.random((T, 21)) < config.joint_dropout] = 0.0
    for _ in range(rng.poisson(config.low_conf_stretches_per_10s * T / fps / 10.0)):
        n = int(rng.integers(int(0.3 * fps), int(fps) + 1))
        s = int(rng.integers(0, max(1, T - n)))
        conf[s : s + n] *= rng.uniform(0.2, 0.5)
        kp[s : s + n] += rng.normal(scale=3 * config.kp_noise_px, size=kp[s : s + n].shape)
    conf[outlier] *= 0.5
    conf[~present] = 0.0
    kp[~present] = 0.0

    deg = math.pi / 180.0
    pose_noise = rng.normal(scale=config.init_pose_noise_deg * deg, size=(T, 15, 3))
    orient_noise = rng.normal(scale=config.init_orient_noise_deg * deg, size=(T, 3))
    init_pose = rotmat_to_axis_angle(axis_angle_to_rotmat(m.hand_pose) @ axis_angle_to_rotmat(torch.from_numpy(pose_noise)))
    init_orient = rotmat_to_axis_angle(axis_angle_to_rotmat(torch.from_numpy(orient_noise)) @ axis_angle_to_rotmat(m.global_orient))
    scale = 1.0 + rng.normal(scale=config.init_depth_bias) + rng.normal(scale=config.init_depth_jitter, size=(T, 1))
    init_transl = m.transl.numpy() * scale + rng.normal(scale=config.init_xy_jitter_m, size=(T, 3)) * np.array([1.0, 1.0, 0.0])
    init_betas = m.betas.numpy() + rng.normal(scale=config.init_betas_noise, size=10)

    return Observations(
        keypoints2d_px=kp, confidence=conf, present=present, image_size=config.image_size, K=K.numpy(),
        fps=fps, timestamps=np.arange(T) / fps, side="right", track_id=0,
        init_global_orient=init_orient.numpy(), init_hand_pose=init_pose.numpy(), init_transl=init_transl,
        init_betas=init_betas, init_present=present.copy(),
        meta={"simulated": True, "seed": seed, "sim_config": dataclasses.asdict(config)},
    )
