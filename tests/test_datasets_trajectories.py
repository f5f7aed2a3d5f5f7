"""21-joint trajectories: loading, uniform resampling, mirroring, the IK hand-off, the Leap recordings."""

from __future__ import annotations

import types
from pathlib import Path

import numpy as np
import pytest
import torch

from handmotion.hand import load_hand_model, mirror_points
from handmotion.motion.datasets import trajectories
from handmotion.motion.datasets.trajectories import (
    LEAP_VALIDATION_RECORDINGS,
    JointTrajectory,
    load_joint_trajectory,
    resample_trajectory,
    trajectory_to_motion,
)
from handmotion.motion.ik import IKConfig
from handmotion.motion.motion import HandMotion


def linear_joints(times: np.ndarray) -> np.ndarray:
    """(T, 21, 3) joints moving at constant velocity: linear interpolation reproduces them exactly."""
    rng = np.random.default_rng(0)
    start, velocity = rng.normal(0, 0.05, (21, 3)), rng.normal(0, 0.1, (21, 3))
    return start + velocity * times[:, None, None]


def nonuniform_times(num_frames: int, seed: int = 1) -> np.ndarray:
    steps = np.random.default_rng(seed).uniform(0.006, 0.012, num_frames - 1)  # ~110 fps with jitter, as Leap tracks
    return np.concatenate([[0.0], np.cumsum(steps)])


def write_track(path: Path, times: np.ndarray, side: str = "left", **extra) -> np.ndarray:
    joints = linear_joints(times)
    np.savez(path, joints=joints.astype(np.float32), timestamps=times, side=np.array(side), **extra)
    return joints


def test_load_palm_rooted_track(tmp_path: Path) -> None:
    (tmp_path / "leap").mkdir()
    times = nonuniform_times(120)
    joints = write_track(tmp_path / "leap" / "pinch__left_3.npz", times, root=np.array("palm"))
    traj = load_joint_trajectory(tmp_path / "leap" / "pinch__left_3.npz")
    assert traj.source == "leap:pinch__left_3" and traj.side == "left" and traj.num_frames == 120
    assert traj.joints.dtype == torch.float64 and traj.timestamps.dtype == torch.float64
    np.testing.assert_allclose(traj.joints.numpy(), joints.astype(np.float32), rtol=0, atol=0)
    assert not traj.joint_mask[:, 0].any() and traj.joint_mask[:, 1:].all()  # the palm centre is not the wrist


def test_load_fps_mask_and_nonfinite(tmp_path: Path) -> None:
    joints = linear_joints(np.arange(10) / 50.0)
    joints[3, 7] = np.nan
    mask = np.ones(21, bool)
    mask[20] = False
    np.savez(tmp_path / "t.npz", joints=joints, fps=np.array(50.0), side=np.array(b"right"), mask=mask)
    traj = load_joint_trajectory(tmp_path / "t.npz")
    torch.testing.assert_close(traj.timestamps, torch.arange(10, dtype=torch.float64) / 50.0)
    assert traj.side == "right" and traj.joint_mask[:, 0].all()  # root defaults to the wrist
    assert not traj.joint_mask[:, 20].any() and not traj.joint_mask[3, 7] and int(traj.joint_mask.sum()) == 10 * 20 - 1
    assert torch.isfinite(traj.joints).all()


def test_load_errors(tmp_path: Path) -> None:
    times = nonuniform_times(10)
    np.savez(tmp_path / "mm.npz", joints=linear_joints(times) * 1000.0, timestamps=times, side=np.array("right"))
    with pytest.raises(ValueError, match="metres"):
        load_joint_trajectory(tmp_path / "mm.npz")
    np.savez(tmp_path / "back.npz", joints=linear_joints(times), timestamps=times[::-1], side=np.array("right"))
    with pytest.raises(ValueError, match="increasing"):
        load_joint_trajectory(tmp_path / "back.npz")
    np.savez(tmp_path / "nots.npz", joints=linear_joints(times), side=np.array("right"))
    with pytest.raises(ValueError, match="missing keys"):
        load_joint_trajectory(tmp_path / "nots.npz")
    np.savez(tmp_path / "shape.npz", joints=np.zeros((10, 16, 3)), timestamps=times, side=np.array("right"))
    with pytest.raises(ValueError, match="expected shape"):
        load_joint_trajectory(tmp_path / "shape.npz")
    np.savez(tmp_path / "side.npz", joints=linear_joints(times), timestamps=times, side=np.array("both"))
    with pytest.raises(ValueError, match="side"):
        load_joint_trajectory(tmp_path / "side.npz")
    with pytest.raises(FileNotFoundError):
        load_joint_trajectory(tmp_path / "missing.npz")


def test_resample_nonuniform_to_uniform_30fps(tmp_path: Path) -> None:
    times = nonuniform_times(300)
    write_track(tmp_path / "t.npz", times, root=np.array("palm"))
    traj = load_joint_trajectory(tmp_path / "t.npz")
    uniform = resample_trajectory(traj, 30.0)
    n = int(np.floor(times[-1] * 30.0 + 1e-6)) + 1
    expected_t = np.arange(n) / 30.0
    np.testing.assert_allclose(uniform.timestamps.numpy(), expected_t, atol=1e-12)
    # the joints move linearly in time, so interpolation at the true stamps is exact
    np.testing.assert_allclose(uniform.joints.numpy(), linear_joints(expected_t).astype(np.float32), atol=1e-6)
    assert not uniform.joint_mask[:, 0].any() and uniform.joint_mask[:, 1:].all()


def test_trajectory_to_motion_mirrors_and_resamples_before_ik(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The IK receives right-hand joints on a uniform 30 fps grid with the palm masked
    (a stand-in fit_ik records its inputs)."""
    times = nonuniform_times(200)
    joints = write_track(tmp_path / "t.npz", times, side="left", root=np.array("palm"))
    traj = load_joint_trajectory(tmp_path / "t.npz")
    seen = {}

    def fake_fit_ik(joints, model, joint_weights, fps, side, config):
        seen.update(joints=joints, weights=joint_weights, fps=fps, side=side, config=config)
        T = joints.shape[0]
        motion = HandMotion(torch.zeros(T, 3), torch.zeros(T, 3), torch.zeros(T, 15, 3), torch.zeros(10), fps=fps, meta={"ik": True})
        return types.SimpleNamespace(motion=motion)

    monkeypatch.setattr(trajectories, "fit_ik", fake_fit_ik)
    motion = trajectory_to_motion(traj, types.SimpleNamespace(side="right"))
    n = int(np.floor(times[-1] * 30.0 + 1e-6)) + 1
    expected = linear_joints(np.arange(n) / 30.0) * np.array([-1.0, 1.0, 1.0])  # mirrored: negate x
    np.testing.assert_allclose(seen["joints"].numpy(), expected.astype(np.float32), atol=1e-6)
    assert seen["fps"] == 30.0 and seen["side"] == "right" and seen["config"] == IKConfig()
    assert torch.all(seen["weights"][:, 0] == 0) and torch.all(seen["weights"][:, 1:] == 1)
    assert motion.num_frames == n and motion.meta["mirrored_from"] == "left" and motion.meta["source"] == traj.source
    assert motion.meta["ik"] and motion.valid.all()
    with pytest.raises(ValueError, match="right hands"):
        trajectory_to_motion(traj, types.SimpleNamespace(side="left"))


def test_trajectory_to_motion_ik_round_trip(tmp_path: Path) -> None:
    """Joints of a known left-hand motion -> trajectory file -> right-hand HandMotion (real IK)
    whose joints are the mirrored input."""
    model = load_hand_model("openhand", side="right").to(torch.float64)
    T = 30
    t = torch.arange(T, dtype=torch.float64) / 30.0
    flexion = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)  # finger flexion is about +z (openhand, right)
    pose = (0.2 + 0.4 * torch.sin(2 * np.pi * 0.5 * t))[:, None, None] * flexion.expand(15, 3)
    right = HandMotion(torch.zeros(T, 3, dtype=torch.float64), torch.zeros(T, 3, dtype=torch.float64), pose,
                       torch.zeros(10, dtype=torch.float64), fps=30.0)
    joints_right = right.joints(model)
    np.savez(tmp_path / "k.npz", joints=mirror_points(joints_right).numpy(), timestamps=t.numpy(), side=np.array("left"))
    motion = trajectory_to_motion(load_joint_trajectory(tmp_path / "k.npz"), model)
    assert motion.side == "right" and motion.fps == 30.0 and motion.num_frames == T and motion.valid.all()
    err = (motion.joints(model) - joints_right).norm(dim=-1)
    assert float(err.mean()) < 1e-3


def test_leap_recordings_and_validation_list(shared_data: Path) -> None:
    folder = shared_data / "real_motion" / "leap"
    files = sorted(folder.glob("*.npz"))
    assert len(files) == 21
    assert set(LEAP_VALIDATION_RECORDINGS) <= {p.stem for p in files}
    for path in files:
        traj = load_joint_trajectory(path)
        assert isinstance(traj, JointTrajectory) and traj.source == f"leap:{path.stem}"
        assert not traj.joint_mask[:, 0].any()  # every Leap track is palm-rooted
        assert 0.9 < traj.duration < 15.0 and traj.side in ("left", "right")
