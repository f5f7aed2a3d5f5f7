"""Observations: validation, immutability, file round trip."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from handmotion.geometry.camera import default_intrinsics
from handmotion.observe.observations import Observations

T = 8


def make_fields(seed: int = 0, **changes) -> dict:
    rng = np.random.default_rng(seed)
    present = np.ones(T, dtype=bool)
    present[3] = False
    kp = rng.uniform(0, 640, (T, 21, 2))
    conf = rng.uniform(0, 1, (T, 21))
    kp[~present] = 0.0
    conf[~present] = 0.0
    fields = dict(
        keypoints2d_px=kp, confidence=conf, present=present, image_size=(640, 480),
        K=default_intrinsics(640, 480).numpy(), fps=30.0, timestamps=np.arange(T) / 30.0 + 1.0,
        side="left", track_id=3, handedness_score=np.where(present, 0.9, 0.0),
        landmarks3d=rng.normal(0, 0.05, (T, 21, 3)), meta={"source": "clip.mp4", "detector": {"tta": True}},
    )
    fields.update(changes)
    return fields


def test_round_trip(tmp_path: Path) -> None:
    obs = Observations(**make_fields(), init_hand_pose=np.zeros((T, 15, 3)), init_betas=np.zeros(10))
    assert obs.num_frames == len(obs) == T
    assert obs.detected_fraction == pytest.approx((T - 1) / T)
    np.testing.assert_array_equal(obs.init_present, np.ones(T, dtype=bool))  # defaulted with init params
    path = tmp_path / "track_3.npz"
    obs.save(path)
    assert [p.name for p in tmp_path.iterdir()] == ["track_3.npz"]  # atomic: no temporary left
    back = Observations.load(path)
    for name in ("keypoints2d_px", "confidence", "present", "K", "timestamps", "handedness_score", "landmarks3d",
                 "init_hand_pose", "init_betas", "init_present"):
        np.testing.assert_array_equal(getattr(back, name), getattr(obs, name), err_msg=name)
    assert back.init_global_orient is None and back.init_transl is None
    assert (back.image_size, back.fps, back.side, back.track_id, back.meta) == (
        (640, 480), 30.0, "left", 3, obs.meta)


def test_minimal_fields_and_float32(tmp_path: Path) -> None:
    fields = make_fields()
    for key in ("handedness_score", "landmarks3d"):
        fields.pop(key)
    fields["keypoints2d_px"] = fields["keypoints2d_px"].astype(np.float32)
    obs = Observations(**fields)
    assert obs.keypoints2d_px.dtype == np.float32 and obs.landmarks3d is None and obs.init_present is None
    obs.save(tmp_path / "o.npz")
    assert Observations.load(tmp_path / "o.npz").keypoints2d_px.dtype == np.float32


def test_frozen_and_copied() -> None:
    fields = make_fields()
    obs = Observations(**fields)
    fields["keypoints2d_px"][0, 0, 0] = -5.0  # the caller's array is copied
    assert obs.keypoints2d_px[0, 0, 0] != -5.0
    with pytest.raises(ValueError):
        obs.confidence[0, 0] = 0.5  # read-only arrays
    with pytest.raises(AttributeError):
        obs.side = "right"  # frozen
    changed = obs.replace(init_transl=np.zeros((T, 3)), init_present=np.arange(T) % 2 == 0)
    assert changed.init_present.sum() == T // 2 and obs.init_transl is None


@pytest.mark.parametrize(
    "change, message",
    [
        (dict(keypoints2d_px=np.zeros((T, 20, 2))), r"keypoints2d_px: expected shape \(T, 21, 2\)"),
        (dict(confidence=np.zeros((T + 1, 21))), "confidence: expected shape"),
        (dict(present=np.ones(T - 1, dtype=bool)), "present: expected shape"),
        (dict(timestamps=np.zeros(T)), "strictly increasing"),
        (dict(landmarks3d=np.full((T, 21, 3), np.nan)), "landmarks3d contains NaN"),
        (dict(side="both"), "side must be one of"),
        (dict(fps=0.0), "fps must be positive"),
        (dict(image_size=(640, 0)), "image_size must be positive"),
        (dict(K=np.eye(3) * -1), "not a pinhole camera matrix"),
        (dict(K=np.zeros((3, 4))), r"K: expected shape \(3, 3\)"),
        (dict(present=np.full(T, 2)), "present must be boolean"),
        (dict(meta={"bad": object()}), "JSON-serialisable"),
        (dict(init_betas=np.zeros(9)), "init_betas: expected shape"),
        (dict(init_present=np.ones(T, dtype=bool)), "no init_\\* parameters"),
        (dict(init_hand_pose=np.zeros((T, 16, 3))), "init_hand_pose: expected shape"),
    ],
)
def test_validation(change, message) -> None:
    with pytest.raises(ValueError, match=message):
        Observations(**make_fields(**change))


def test_confidence_rules() -> None:
    fields = make_fields()
    with pytest.raises(ValueError, match=r"confidence must lie in \[0, 1\]"):
        Observations(**{**fields, "confidence": fields["confidence"] + 1.0})
    conf = fields["confidence"].copy()
    conf[3] = 0.5  # frame 3 has no detection
    with pytest.raises(ValueError, match="0 on frames where present is False"):
        Observations(**{**fields, "confidence": conf})
    kp = fields["keypoints2d_px"].copy()
    kp[3, 0, 0] = np.nan  # NaN is not a way to mark a missing frame
    with pytest.raises(ValueError, match="keypoints2d_px contains NaN"):
        Observations(**{**fields, "keypoints2d_px": kp})
    one_frame = {k: fields[k][:1] for k in ("keypoints2d_px", "confidence", "present", "timestamps",
                                            "handedness_score", "landmarks3d")}
    with pytest.raises(ValueError, match="at least 2 frames"):
        Observations(**{**fields, **one_frame})

def test_load_errors(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="observations file not found"):
        Observations.load(tmp_path / "nope.npz")
    (tmp_path / "junk.npz").write_text("junk")
    with pytest.raises(ValueError, match="not a readable .npz"):
        Observations.load(tmp_path / "junk.npz")
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    with pytest.raises(ValueError, match="is not an observations file"):
        Observations.load(tmp_path / "other.npz")
