"""AMASS loader on small SMPL-H / SMPL-X files written at test time."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from handmotion.hand.mirror import mirror_axis_angle
from handmotion.motion.datasets.amass import amass_source_id, find_amass_files, iter_amass, load_amass_hands
from handmotion.motion.datasets.mocap import HAND_POSE_VARIANCE_MIN, crop_middle, hand_pose_variance


def smooth_hand_poses(num_frames: int, fps: float, seed: int) -> np.ndarray:
    """(T, 45) captured-looking hand poses: sinusoids of 0.3 rad around a random posture."""
    rng = np.random.default_rng(seed)
    t = np.arange(num_frames)[:, None] / fps
    return rng.normal(0, 0.2, 45) + 0.3 * np.sin(2 * np.pi * rng.uniform(0.2, 1.0, 45) * t + rng.uniform(0, 6, 45))


def write_amass(path: Path, num_frames: int, fps: float, model: str = "smplh", captured=("right",), gender="male", seed=0) -> np.ndarray:
    """An AMASS-like npz; uncaptured hands hold one constant pose (a MANO-like hands_mean)."""
    dims, left, right, rate_key = {"smplh": (156, 66, 111, "mocap_framerate"), "smplx": (165, 75, 120, "mocap_frame_rate")}[model]
    rng = np.random.default_rng(seed + 100)
    poses = rng.normal(0, 0.1, (num_frames, dims))
    for side, start in (("left", left), ("right", right)):
        poses[:, start : start + 45] = smooth_hand_poses(num_frames, fps, seed + start) if side in captured else rng.normal(0, 0.2, 45)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, poses=poses, trans=rng.normal(0, 1, (num_frames, 3)), betas=np.zeros(16),
             gender=np.array(gender), **{rate_key: np.array(fps)})
    return poses


def test_smplh_right_hand_values_at_30fps(tmp_path: Path) -> None:
    poses = write_amass(tmp_path / "a.npz", num_frames=150, fps=60.0, captured=("right",), gender="male")
    motions = load_amass_hands(tmp_path / "a.npz", source="amass:X/a")
    assert len(motions) == 1  # the constant left hand is skipped
    m = motions[0]
    assert m.side == "right" and m.fps == 30.0 and m.meta["hand"] == "right" and m.meta["source"] == "amass:X/a"
    assert m.meta["gender"] == "male" and m.meta["model"] == "smplh"
    keep = crop_middle(150)  # middle 90%: 7 frames off each end
    assert (keep.start, keep.stop) == (7, 143)
    expected = torch.from_numpy(poses[keep][::2, 111:156].reshape(-1, 15, 3))  # 60 -> 30 fps hits every other frame
    assert m.num_frames == expected.shape[0] == 68
    torch.testing.assert_close(m.hand_pose, expected, atol=1e-9, rtol=0)
    assert torch.all(m.global_orient == 0) and torch.all(m.transl == 0) and torch.all(m.betas == 0)


def test_smplx_left_hand_is_mirrored_and_bytes_gender(tmp_path: Path) -> None:
    poses = write_amass(tmp_path / "b.npz", num_frames=120, fps=30.0, model="smplx", captured=("left",), gender=b"female")
    (m,) = load_amass_hands(tmp_path / "b.npz")
    assert m.side == "right" and m.meta["hand"] == "left" and m.meta["mirrored_from"] == "left"
    assert m.meta["gender"] == "female" and m.meta["model"] == "smplx" and m.meta["source"] == "amass:b"
    left = torch.from_numpy(poses[crop_middle(120), 75:120].reshape(-1, 15, 3))
    torch.testing.assert_close(m.hand_pose, mirror_axis_angle(left), atol=1e-9, rtol=0)
    assert torch.allclose(m.hand_pose[..., 0], left[..., 0]) and torch.allclose(m.hand_pose[..., 1:], -left[..., 1:])


def test_both_hands_and_skips(tmp_path: Path) -> None:
    write_amass(tmp_path / "both.npz", 200, 100.0, captured=("left", "right"))
    assert [m.meta["hand"] for m in load_amass_hands(tmp_path / "both.npz")] == ["left", "right"]
    write_amass(tmp_path / "none.npz", 200, 100.0, captured=())
    assert load_amass_hands(tmp_path / "none.npz") == []
    write_amass(tmp_path / "short.npz", 100, 100.0, captured=("right",))  # 0.9 s after cropping
    assert load_amass_hands(tmp_path / "short.npz") == []
    np.savez(tmp_path / "shape.npz", betas=np.zeros(16), gender=np.array("male"))
    assert load_amass_hands(tmp_path / "shape.npz") == []


def test_variance_threshold() -> None:
    still = torch.full((50, 15, 3), 0.3, dtype=torch.float64)
    assert hand_pose_variance(still) == 0.0
    moving = still + 0.2 * torch.sin(torch.arange(50.0, dtype=torch.float64))[:, None, None]
    assert hand_pose_variance(moving) > HAND_POSE_VARIANCE_MIN


def test_not_amass_files_raise(tmp_path: Path) -> None:
    np.savez(tmp_path / "other.npz", joints=np.zeros((3, 21, 3)))
    with pytest.raises(ValueError, match="not an AMASS motion file"):
        load_amass_hands(tmp_path / "other.npz")
    np.savez(tmp_path / "norate.npz", poses=np.zeros((3, 156)))
    with pytest.raises(ValueError, match="frame rate"):
        load_amass_hands(tmp_path / "norate.npz")
    np.savez(tmp_path / "wide.npz", poses=np.zeros((3, 99)), mocap_framerate=np.array(30.0))
    with pytest.raises(ValueError, match="SMPL-H"):
        load_amass_hands(tmp_path / "wide.npz")
    (tmp_path / "text.npz").write_text("not a zip")
    with pytest.raises(ValueError, match="not a readable"):
        load_amass_hands(tmp_path / "text.npz")
    with pytest.raises(FileNotFoundError):
        load_amass_hands(tmp_path / "missing.npz")


@pytest.mark.parametrize("damage", ["truncated", "member"])
def test_damaged_amass_file_is_a_value_error(tmp_path: Path, damage: str) -> None:
    """A cut-off download fails at the zip directory; zeroed bytes inside the 'poses'
    member only fail its CRC when it is read: both are one ValueError naming the file."""
    write_amass(tmp_path / "good.npz", 200, 120.0)
    data = bytearray((tmp_path / "good.npz").read_bytes())
    if damage == "truncated":
        data = data[: len(data) // 2]
    else:
        data[len(data) // 3 : len(data) // 3 + 64] = bytes(64)
    (tmp_path / "bad.npz").write_bytes(bytes(data))
    with pytest.raises(ValueError, match="bad.npz"):
        load_amass_hands(tmp_path / "bad.npz")


def test_iter_amass_selects_subsets_and_names_sources(tmp_path: Path) -> None:
    write_amass(tmp_path / "GRAB" / "s1" / "apple_eat_1_stageii.npz", 200, 60.0, model="smplx", captured=("right",))
    np.savez(tmp_path / "GRAB" / "s1" / "shape.npz", betas=np.zeros(16), gender=np.array("male"))
    write_amass(tmp_path / "TCDHands" / "ExperimentDatabase" / "typing_poses.npz", 200, 60.0, captured=("left", "right"))
    write_amass(tmp_path / "CMU" / "01" / "walk_poses.npz", 200, 60.0, captured=("right",))
    assert amass_source_id(tmp_path / "GRAB" / "s1" / "apple_eat_1_stageii.npz", tmp_path) == "amass:GRAB/s1/apple_eat_1"
    assert len(find_amass_files(tmp_path, ("GRAB",))) == 2
    motions = list(iter_amass(tmp_path, progress=False))  # default subsets: GRAB, TCDHands, SAMP (absent: warned)
    assert sorted(m.meta["source"] for m in motions) == ["amass:GRAB/s1/apple_eat_1", "amass:TCDHands/ExperimentDatabase/typing",
                                                           "amass:TCDHands/ExperimentDatabase/typing"]
    with pytest.raises(FileNotFoundError, match="none of the AMASS subsets"):
        list(iter_amass(tmp_path, ("SAMP",), progress=False))
