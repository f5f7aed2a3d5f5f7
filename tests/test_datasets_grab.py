"""GRAB loader on small GRAB-layout object-array npz files written at test time."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from handmotion.hand.mirror import mirror_axis_angle, mirror_points
from handmotion.motion.datasets.grab import iter_grab, load_grab_hands, read_grab_npz
from handmotion.motion.datasets.mocap import crop_middle


def hand_params(num_frames: int, seed: int, captured: bool = True) -> dict:
    rng = np.random.default_rng(seed)
    t = np.arange(num_frames)[:, None] / 120.0
    fullpose = rng.normal(0, 0.2, 45) + (0.3 * np.sin(2 * np.pi * rng.uniform(0.2, 1, 45) * t) if captured else 0.0)
    return {
        "params": {
            "global_orient": rng.normal(0, 0.5, (num_frames, 3)).astype(np.float32),
            "hand_pose": rng.normal(0, 1, (num_frames, 24)).astype(np.float32),
            "transl": rng.normal(0, 0.3, (num_frames, 3)).astype(np.float32),
            "fullpose": np.broadcast_to(fullpose, (num_frames, 45)).astype(np.float32),
        },
        "vtemp": "tools/subject_meshes/male/s1_rhand.ply",
    }


def write_grab(path: Path, num_frames: int = 240, left_captured: bool = True, seed: int = 0) -> dict:
    """A GRAB-layout sequence: dicts stored as 0-d object arrays, as GRAB's files are."""
    data = {"rhand": hand_params(num_frames, seed), "lhand": hand_params(num_frames, seed + 1, left_captured)}
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, rhand=np.array(data["rhand"], dtype=object), lhand=np.array(data["lhand"], dtype=object),
             framerate=np.array(120.0), n_frames=np.array(num_frames), sbj_id=np.array("s1"),
             obj_name=np.array("apple"), motion_intent=np.array("eat"), gender=np.array("male"),
             body=np.array({"params": {"fullpose": np.zeros((num_frames, 165))}}, dtype=object))
    return data


def test_right_and_mirrored_left_values(tmp_path: Path) -> None:
    data = write_grab(tmp_path / "apple_eat_1.npz")
    left, right = load_grab_hands(tmp_path / "apple_eat_1.npz")
    assert left.meta["hand"] == "left" and left.meta["mirrored_from"] == "left" and right.meta["hand"] == "right"
    keep = crop_middle(240)
    frames = slice(keep.start, keep.stop, 4)  # 120 -> 30 fps: every 4th frame
    for motion, params, mirrored in ((right, data["rhand"]["params"], False), (left, data["lhand"]["params"], True)):
        assert motion.side == "right" and motion.fps == 30.0 and motion.meta["source"] == "grab:apple_eat_1"
        pose = torch.from_numpy(params["fullpose"][frames].astype(np.float64)).reshape(-1, 15, 3)
        orient = torch.from_numpy(params["global_orient"][frames].astype(np.float64))
        transl = torch.from_numpy(params["transl"][frames].astype(np.float64))
        if mirrored:
            pose, orient, transl = mirror_axis_angle(pose), mirror_axis_angle(orient), mirror_points(transl)
        assert motion.num_frames == pose.shape[0]
        torch.testing.assert_close(motion.hand_pose, pose, atol=1e-6, rtol=0)
        torch.testing.assert_close(motion.global_orient, orient, atol=1e-6, rtol=0)
        torch.testing.assert_close(motion.transl, transl, atol=1e-6, rtol=0)
        assert motion.meta["obj_name"] == "apple" and motion.meta["native_fps"] == 120.0


def test_uncaptured_hand_skipped_and_iter_sources(tmp_path: Path) -> None:
    write_grab(tmp_path / "s1" / "apple_eat_1.npz", left_captured=False)
    write_grab(tmp_path / "s2" / "cup_drink_2.npz", seed=5)
    motions = list(iter_grab(tmp_path, progress=False))
    assert [(m.meta["source"], m.meta["hand"]) for m in motions] == [
        ("grab:s1/apple_eat_1", "right"), ("grab:s2/cup_drink_2", "left"), ("grab:s2/cup_drink_2", "right")]


def test_restricted_unpickler_reads_numpy_and_refuses_other_objects(tmp_path: Path) -> None:
    data = write_grab(tmp_path / "seq.npz")
    read = read_grab_npz(tmp_path / "seq.npz")
    assert read["sbj_id"] == "s1" and float(read["framerate"]) == 120.0
    np.testing.assert_array_equal(read["rhand"]["params"]["fullpose"], data["rhand"]["params"]["fullpose"])

    calls: list[str] = []

    class Payload:  # unpickling this would call calls.append
        def __reduce__(self):
            return (calls.append, ("executed",))

    np.savez(tmp_path / "evil.npz", rhand=np.array({"params": Payload()}, dtype=object))
    with pytest.raises(ValueError, match="refusing to unpickle"):
        read_grab_npz(tmp_path / "evil.npz")
    assert calls == []


def test_bad_files(tmp_path: Path) -> None:
    np.savez(tmp_path / "amass_like.npz", poses=np.zeros((5, 156)))
    with pytest.raises(ValueError, match="not a GRAB sequence"):
        load_grab_hands(tmp_path / "amass_like.npz")
    bad = {"params": {"fullpose": np.zeros((5, 30)), "global_orient": np.zeros((5, 3)), "transl": np.zeros((5, 3))}}
    np.savez(tmp_path / "bad.npz", rhand=np.array(bad, dtype=object))
    with pytest.raises(ValueError, match="fullpose"):
        load_grab_hands(tmp_path / "bad.npz")
    (tmp_path / "text.npz").write_text("no zip")
    with pytest.raises(ValueError, match="not a readable GRAB"):
        load_grab_hands(tmp_path / "text.npz")
    with pytest.raises(FileNotFoundError):
        iter_grab(tmp_path / "missing")
