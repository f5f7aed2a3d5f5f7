"""prepare_clipset on a tiny mix of every source kind; clipset_stats / format_stats."""

from __future__ import annotations

import types
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import torch

from handmotion.constants import EVAL_SEED_BASE
from handmotion.motion.clipset import ClipSet
from handmotion.motion.datasets import trajectories
from handmotion.motion.motion import HandMotion
from handmotion.motion.prepare import (
    clipset_stats,
    format_stats,
    mocap_sequence_key,
    prepare_clipset,
    random_val_keys,
)


def captured_poses(num_frames: int, fps: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.arange(num_frames)[:, None] / fps
    return 0.3 * np.sin(2 * np.pi * rng.uniform(0.2, 1.0, 45) * t + rng.uniform(0, 6, 45))


def write_amass_smplx(path: Path, num_frames: int, fps: float, hands: tuple[str, ...], seed: int) -> None:
    poses = np.zeros((num_frames, 165))
    for side, start in (("left", 75), ("right", 120)):
        if side in hands:
            poses[:, start : start + 45] = captured_poses(num_frames, fps, seed + start)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, poses=poses, trans=np.zeros((num_frames, 3)), mocap_frame_rate=np.array(fps), gender=np.array("neutral"))


def write_grab(path: Path, num_frames: int, seed: int) -> None:
    def hand(s: int) -> np.ndarray:
        params = {"fullpose": captured_poses(num_frames, 120.0, s), "global_orient": np.zeros((num_frames, 3)), "transl": np.zeros((num_frames, 3))}
        return np.array({"params": params, "vtemp": "x.ply"}, dtype=object)

    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, rhand=hand(seed), lhand=hand(seed + 1), framerate=np.array(120.0))


def write_leap(path: Path, seconds: float) -> None:
    times = np.arange(int(seconds * 100) + 1) / 100.0
    joints = np.random.default_rng(0).normal(0, 0.05, (21, 3)) + 0.01 * np.sin(times)[:, None, None]
    np.savez(path, joints=joints, timestamps=times, side=np.array("right"), root=np.array("palm"))


@pytest.fixture
def fake_ik(monkeypatch: pytest.MonkeyPatch) -> None:
    """A stand-in fit_ik (the real one is tested in test_ik.py) returning a fixed pose of the right length."""

    def fit_ik(joints, model, joint_weights, fps, side, config):
        T = joints.shape[0]
        return types.SimpleNamespace(motion=HandMotion(torch.zeros(T, 3), torch.zeros(T, 3), 0.1 * torch.ones(T, 15, 3), torch.zeros(10), fps=fps))

    monkeypatch.setattr(trajectories, "fit_ik", fit_ik)


@pytest.fixture
def sources(tmp_path: Path) -> dict[str, Path]:
    amass = tmp_path / "amass"
    write_amass_smplx(amass / "GRAB" / "s1" / "apple_eat_1_stageii.npz", 360, 60.0, ("left", "right"), seed=0)  # 1 clip per hand
    write_amass_smplx(amass / "GRAB" / "s2" / "cup_drink_1_stageii.npz", 720, 60.0, ("right",), seed=1)  # 2 clips
    write_amass_smplx(amass / "TCDHands" / "exp" / "typing_stageii.npz", 360, 60.0, ("right",), seed=2)  # 1 clip
    write_amass_smplx(amass / "SAMP" / "short_stageii.npz", 200, 60.0, ("right",), seed=3)  # 3 s: too short for a clip
    write_amass_smplx(amass / "CMU" / "01" / "walk_stageii.npz", 720, 60.0, ("right",), seed=4)  # not a default subset
    grab = tmp_path / "grab"
    write_grab(grab / "s1" / "apple_eat_1.npz", 720, seed=10)  # the same take as amass GRAB/s1/apple_eat_1: 1 clip per hand
    write_grab(grab / "s3" / "mug_pass_1.npz", 720, seed=11)
    leap = tmp_path / "leap"
    leap.mkdir()
    write_leap(leap / "rollAndPitchWithEntry__right_11.npz", 6.0)  # validation list; 181 frames -> 2 clips at stride 32
    write_leap(leap / "brian__right_3.npz", 6.0)
    write_leap(leap / "gun__right_1.npz", 1.2)  # shorter than a clip: skipped
    return {"amass": amass, "grab": grab, "leap": leap, "out": tmp_path / "clips.npz"}


def test_prepare_mix_counts_and_split_by_source(sources: dict[str, Path], fake_ik: None) -> None:
    cs = prepare_clipset(
        sources["out"], amass_dir=sources["amass"], grab_dir=sources["grab"], trajectories_dir=sources["leap"],
        n_synth=6, synth_seed=7, val_fraction=0.5, seed=0, progress=False, hand_model=types.SimpleNamespace(side="right"),
    )
    assert cs.hand_pose.shape[1:] == (128, 15, 3) and cs.fps == 30.0
    kinds = [s.split(":")[0] for s in cs.source]
    assert kinds.count("amass") == 5 and kinds.count("grab") == 4 and kinds.count("leap") == 4 and kinds.count("synth") == 6
    assert "amass:CMU/01/walk" not in cs.source
    train, val = set(cs.subset("train").source), set(cs.subset("val").source)
    assert not train & val and train and val
    # the same take from AMASS and from GRAB's own files is on one side of the split
    split_of = dict(zip(cs.source, cs.split))
    assert split_of["amass:GRAB/s1/apple_eat_1"] == split_of["grab:s1/apple_eat_1"]
    assert split_of["leap:rollAndPitchWithEntry__right_11"] == "val" and split_of["leap:brian__right_3"] == "train"
    assert sum(s.startswith("synth:") for s in val) == 3  # val_fraction of the generated clips
    counts = cs.meta["counts"]
    assert counts["leap"] == {"train": {"clips": 2, "sources": 1}, "val": {"clips": 2, "sources": 1}}
    assert sum(e["clips"] for k in counts.values() for e in k.values()) == len(cs)
    assert set(cs.meta["skipped_short"]) == {"amass:SAMP/short", "leap:gun__right_1"}
    assert cs.meta["leap_validation_recordings"] == ["rollAndPitchWithEntry__right_11"]
    assert cs.meta["args"]["synth_seed"] == 7 and cs.meta["package_version"]

    back = ClipSet.load(sources["out"])
    torch.testing.assert_close(back.hand_pose, cs.hand_pose, rtol=0, atol=0)
    again = prepare_clipset(sources["out"].with_name("again.npz"), amass_dir=sources["amass"], grab_dir=sources["grab"],
                            n_synth=6, synth_seed=7, val_fraction=0.5, seed=0, progress=False)
    assert dict(zip(again.source, again.split)).items() <= split_of.items()  # deterministic for a seed

    stats = clipset_stats(sources["out"])
    assert stats["clips"] == len(cs) and stats["by_kind"]["leap"]["val"]["clips"] == 2
    assert stats["by_kind"]["synth"]["train"]["frames"] == 3 * 128 and stats["splits"]["val"] == int((cs.split == "val").sum())
    assert stats["pose"]["mean_angle_deg"] > 0 and len(stats["pose"]["per_joint"]) == 15
    text = format_stats(stats)
    assert f"{len(cs)} clips x 128 frames" in text
    assert any(line.split()[:4] == ["leap", "val", "2", "1"] for line in text.splitlines())


def test_trajectory_speeds_cut_each_recording_at_every_speed_in_its_own_split(tmp_path: Path, fake_ik: None) -> None:
    leap = tmp_path / "leap"
    leap.mkdir()
    write_leap(leap / "rollAndPitchWithEntry__right_11.npz", 6.0)  # validation list; 181 frames at 30 fps
    write_leap(leap / "brian__right_3.npz", 6.0)
    write_leap(leap / "grab__right_12.npz", 3.0)  # 91 frames: a clip only when slowed to 0.6x (151 frames)
    write_leap(leap / "gun__right_1.npz", 1.2)  # 37 frames: no clip at any of these speeds
    cs = prepare_clipset(tmp_path / "c.npz", trajectories_dir=leap, progress=False, trajectory_speeds=(0.6, 1.0),
                         trajectory_clip_stride=16, hand_model=types.SimpleNamespace(side="right"))
    per_source = Counter(cs.source)
    # 181 frames: (181 - 128) // 16 + 1 = 4 clips as recorded; 0.6x: 301 frames, 11 clips
    assert per_source == {"leap:rollAndPitchWithEntry__right_11": 15, "leap:brian__right_3": 15, "leap:grab__right_12": 2}
    assert dict(zip(cs.source, cs.split)) == {"leap:rollAndPitchWithEntry__right_11": "val", "leap:brian__right_3": "train",
                                              "leap:grab__right_12": "train"}
    assert cs.meta["skipped_short"] == ["leap:gun__right_1"] and cs.meta["args"]["trajectory_speeds"] == [0.6, 1.0]
    for bad in ((), (1.0, 1.0), (0.0,)):
        with pytest.raises(ValueError, match="trajectory_speeds"):
            prepare_clipset(tmp_path / "d.npz", trajectories_dir=leap, progress=False, trajectory_speeds=bad)


def test_fixed_leap_list_applies_without_validation_clips(tmp_path: Path, fake_ik: None) -> None:
    leap = tmp_path / "leap"
    leap.mkdir()
    for name in ("brian__right_3", "confidence-demo__right_17", "confidence-74fps__right_31"):
        write_leap(leap / f"{name}.npz", 6.0)
    write_leap(leap / "wave__right_11.npz", 1.0)  # on the validation list, too short for a clip
    cs = prepare_clipset(tmp_path / "c.npz", trajectories_dir=leap, val_fraction=0.5, progress=False,
                         hand_model=types.SimpleNamespace(side="right"))
    assert set(cs.split) == {"train"} and len(cs) == 6  # no random split of the listed folder
    assert cs.meta["leap_validation_recordings"] == ["wave__right_11"]


def test_split_helpers() -> None:
    assert mocap_sequence_key("amass:GRAB/s1/x") == mocap_sequence_key("grab:s1/x") == "GRAB/s1/x"
    keys = [f"k{i}" for i in range(20)]
    val = random_val_keys(keys, 0.25, seed=0, group=0)
    assert len(val) == 5 and val == random_val_keys(list(reversed(keys)), 0.25, seed=0, group=0)
    assert val != random_val_keys(keys, 0.25, seed=1, group=0)
    assert len(random_val_keys(["a", "b"], 0.1, seed=0, group=0)) == 1 and random_val_keys(["a"], 0.1, 0, 0) == set()
    assert random_val_keys(keys, 0.0, 0, 0) == set()


def test_prepare_rejects_bad_arguments(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="no motion source"):
        prepare_clipset(tmp_path / "c.npz")
    with pytest.raises(ValueError, match="evaluation"):
        prepare_clipset(tmp_path / "c.npz", n_synth=1, synth_seed=EVAL_SEED_BASE)
    with pytest.raises(ValueError, match="val_fraction"):
        prepare_clipset(tmp_path / "c.npz", n_synth=1, val_fraction=1.0)
    with pytest.raises(FileNotFoundError):
        prepare_clipset(tmp_path / "missing" / "c.npz", n_synth=1)
    write_amass_smplx(tmp_path / "amass" / "GRAB" / "s1" / "short_stageii.npz", 100, 60.0, ("right",), seed=0)
    with pytest.raises(ValueError, match="no clip of 128 frames"):
        prepare_clipset(tmp_path / "c.npz", amass_dir=tmp_path / "amass", progress=False)
