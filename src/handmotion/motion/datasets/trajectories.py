"""21-joint hand trajectories: recorded 3D joint positions over time, and their
conversion to HandMotion through inverse kinematics.

File format (.npz, one hand track per file; the format of
``shared/data/real_motion/leap``):

| key | shape / type | meaning |
| --- | --- | --- |
| ``joints`` | (T, 21, 3) float | positions in metres, OpenPose/MediaPipe joint order |
| ``timestamps`` | (T,) float | seconds, strictly increasing (spacing may be non-uniform) |
| ``fps`` | scalar | alternative to ``timestamps`` for uniformly sampled tracks |
| ``side`` | str | ``'right'`` or ``'left'`` |
| ``mask`` | (T, 21) or (21,) bool, optional | joints that were observed |
| ``root`` | str, optional | what joint 0 is: ``'wrist'`` (default) or ``'palm'`` |

When ``root`` is ``'palm'`` (every Leap Motion track: joint 0 is the palm centre,
not the wrist), joint 0 is masked out (weight 0 in the IK) rather than estimated:
the wrist is then determined by the fitted hand model from the 20 finger joints.
Non-finite joint values are masked too (and set to 0 so that arithmetic stays finite).

``trajectory_to_motion`` mirrors left hands to right (negate x of the points), puts
the joints on a uniform 30 fps grid by linear interpolation of the positions at the
original time stamps (IK at the native, non-uniform frames followed by
``HandMotion.resample`` would treat the frames as evenly spaced), then fits the
right hand model by IK. The result is a right hand; ``meta['mirrored_from']`` is
``'left'`` for mirrored tracks.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from handmotion.constants import PRIOR_FPS, SIDES
from handmotion.geometry.checks import check_shape
from handmotion.geometry.interpolate import resample_times, uniform_grid
from handmotion.hand.joints import NUM_KEYPOINTS
from handmotion.hand.mirror import mirror_points
from handmotion.io import load_npz
from handmotion.motion.ik import IKConfig, fit_ik
from handmotion.motion.motion import HandMotion

ROOTS = ("wrist", "palm")
# A hand spans ~0.2 m; a per-frame joint spread above this means the file is not in metres.
_MAX_PLAUSIBLE_SPREAD_M = 1.0

# Fixed validation recordings of shared/data/real_motion/leap (5 of 21 tracks, ~24%), so
# that the real-motion benchmark and the prior's training use the same split. Both hands
# of a take stay on the same side of the split (three-claps). Gestures covered: clapping
# (two hands), pinching, waving, roll and pitch of the whole hand. Only tracks of at least
# 128 frames at 30 fps give training clips (rollAndPitchWithEntry does); the shorter
# ones still serve the benchmark.
LEAP_VALIDATION_RECORDINGS: tuple[str, ...] = (
    "three-claps__left_23",
    "three-claps__right_10",
    "pinch__right_31",
    "wave__right_11",
    "rollAndPitchWithEntry__right_11",
)


def leap_training_recordings(folder: str | Path) -> list[str]:
    """Sorted names of the recordings ``folder/<name>.npz`` outside
    ``LEAP_VALIDATION_RECORDINGS`` (the tuning splits: the shipped prior trained on them)."""
    return sorted(p.stem for p in Path(folder).glob("*.npz") if p.stem not in LEAP_VALIDATION_RECORDINGS)


@dataclasses.dataclass(frozen=True)
class JointTrajectory:
    """One recorded hand track.

    joints (T, 21, 3) float64 metres, OpenPose order; timestamps (T,) float64 seconds,
    strictly increasing; side ``'right'``/``'left'``; joint_mask (T, 21) bool, True where
    a joint was observed (joint 0 is False for palm-rooted tracks); source: an id such
    as ``'leap:grab__right_12'`` (folder name, colon, file stem).
    """

    joints: torch.Tensor
    timestamps: torch.Tensor
    side: str
    joint_mask: torch.Tensor
    source: str

    def __post_init__(self) -> None:
        check_shape(self.joints, ("T", NUM_KEYPOINTS, 3), "joints")
        T = self.joints.shape[0]
        check_shape(self.timestamps, (T,), "timestamps")
        check_shape(self.joint_mask, (T, NUM_KEYPOINTS), "joint_mask")
        if self.side not in SIDES:
            raise ValueError(f"side must be one of {SIDES}, got {self.side!r}")
        if T >= 2 and not bool((self.timestamps.diff() > 0).all()):
            raise ValueError(f"{self.source}: timestamps must be strictly increasing")

    @property
    def num_frames(self) -> int:
        return self.joints.shape[0]

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return float(self.timestamps[-1] - self.timestamps[0])


def _scalar_str(value: np.ndarray, key: str, path: Path) -> str:
    if value.ndim != 0:
        raise ValueError(f"{path}: '{key}' must be a single string, got an array of shape {value.shape}")
    item = value.item()
    return item.decode() if isinstance(item, bytes) else str(item)


def load_joint_trajectory(path: str | os.PathLike) -> JointTrajectory:
    """Read a 21-joint trajectory .npz (format in the module docstring)."""
    path = Path(path)
    arrays, _ = load_npz(path, what="joint trajectory")
    missing = [k for k in ("joints", "side") if k not in arrays]
    if "timestamps" not in arrays and "fps" not in arrays:
        missing.append("timestamps (or fps)")
    if missing:
        raise ValueError(f"{path} is not a joint trajectory: missing keys {missing}")

    joints = torch.from_numpy(np.asarray(arrays["joints"], dtype=np.float64))
    check_shape(joints, ("T", NUM_KEYPOINTS, 3), f"{path.name}: joints")
    T = joints.shape[0]
    if T < 1:
        raise ValueError(f"{path}: the trajectory has no frames")
    if "timestamps" in arrays:
        timestamps = torch.from_numpy(np.asarray(arrays["timestamps"], dtype=np.float64).reshape(-1))
    else:
        fps = float(arrays["fps"])
        if not np.isfinite(fps) or fps <= 0:
            raise ValueError(f"{path}: fps must be positive, got {fps}")
        timestamps = torch.arange(T, dtype=torch.float64) / fps
    check_shape(timestamps, (T,), f"{path.name}: timestamps")

    if "mask" in arrays:
        mask = torch.from_numpy(np.asarray(arrays["mask"]).astype(bool))
        if mask.shape == (NUM_KEYPOINTS,):
            mask = mask.expand(T, NUM_KEYPOINTS)
        check_shape(mask, (T, NUM_KEYPOINTS), f"{path.name}: mask")
        mask = mask.clone()
    else:
        mask = torch.ones(T, NUM_KEYPOINTS, dtype=torch.bool)
    root = _scalar_str(arrays["root"], "root", path) if "root" in arrays else "wrist"
    if root not in ROOTS:
        raise ValueError(f"{path}: root must be one of {ROOTS}, got {root!r}")
    if root == "palm":
        mask[:, 0] = False
    finite = torch.isfinite(joints).all(-1)
    mask &= finite
    joints = torch.where(finite[..., None], joints, torch.zeros_like(joints))

    w = mask[..., None].to(joints.dtype)
    centre = (w * joints).sum(1, keepdim=True) / w.sum(1, keepdim=True).clamp(min=1)
    spread = ((joints - centre).norm(dim=-1) * mask).amax(1)
    if float(spread.median()) > _MAX_PLAUSIBLE_SPREAD_M:
        raise ValueError(f"{path}: the hand spans {float(spread.median()):.2f} m per frame; positions must be in metres")

    side = _scalar_str(arrays["side"], "side", path)
    return JointTrajectory(joints=joints, timestamps=timestamps, side=side, joint_mask=mask, source=f"{path.parent.name}:{path.stem}")


def resample_trajectory(traj: JointTrajectory, fps: float = PRIOR_FPS) -> JointTrajectory:
    """Interpolate the joints linearly onto a uniform ``fps`` grid starting at the
    first time stamp; a resampled joint is observed when both frames it comes from are."""
    if fps <= 0:
        raise ValueError(f"fps must be positive, got {fps}")
    t0 = traj.timestamps[0]
    dst = t0 + uniform_grid(traj.duration, fps)
    i0, i1, alpha = resample_times(traj.timestamps, dst)
    a = alpha.to(traj.joints.dtype)[:, None, None]
    joints = (1 - a) * traj.joints[i0] + a * traj.joints[i1]
    m0, m1 = traj.joint_mask[i0], traj.joint_mask[i1]
    mask = torch.where((alpha <= 1e-9)[:, None], m0, torch.where((alpha >= 1 - 1e-9)[:, None], m1, m0 & m1))
    return dataclasses.replace(traj, joints=joints, timestamps=dst, joint_mask=mask)


def mirror_trajectory(traj: JointTrajectory) -> JointTrajectory:
    """The same track as performed by the other hand (negate x of every point)."""
    return dataclasses.replace(traj, joints=mirror_points(traj.joints), side="left" if traj.side == "right" else "right")


def trajectory_to_motion(traj: JointTrajectory, model: Any, ik_config: IKConfig | None = None) -> HandMotion:
    """Fit a right-hand HandMotion at 30 fps to a joint trajectory (module docstring).

    ``model``: the right hand model (``handmotion.hand.load_hand_model(..., side="right")``);
    ``ik_config``: the IK settings (default: ``IKConfig()``).
    Frames with no observed joint (or too few for the IK) are filled by the IK from their
    neighbours and marked ``valid=False``.
    """
    if getattr(model, "side", "right") != "right":
        raise ValueError(f"trajectory_to_motion fits right hands (left tracks are mirrored in); got a {model.side} model")
    mirrored_from = traj.side if traj.side == "left" else None
    right = mirror_trajectory(traj) if mirrored_from else traj
    uniform = resample_trajectory(right, PRIOR_FPS)
    result = fit_ik(
        uniform.joints, model, joint_weights=uniform.joint_mask.to(uniform.joints.dtype), fps=PRIOR_FPS,
        side="right", config=IKConfig() if ik_config is None else ik_config,
    )
    motion = result.motion
    meta = {**motion.meta, "source": traj.source, "native_frames": traj.num_frames, "native_duration_s": traj.duration}
    if mirrored_from:
        meta["mirrored_from"] = mirrored_from
    return motion.replace(valid=motion.valid & uniform.joint_mask.any(-1), meta=meta)
