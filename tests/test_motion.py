"""HandMotion: validation, slicing, clips, resampling, mirroring, geometry, files."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from handmotion.hand import load_hand_model, mirror_points
from handmotion.motion import HandMotion


def make_motion(T: int = 20, fps: float = 30.0, seed: int = 0, side: str = "right") -> HandMotion:
    g = torch.Generator().manual_seed(seed)
    t = torch.arange(T, dtype=torch.float64)[:, None]
    return HandMotion(
        global_orient=0.02 * t * torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64),
        transl=0.001 * t * torch.tensor([1.0, 2.0, 3.0], dtype=torch.float64),
        hand_pose=0.3 * torch.rand(T, 15, 3, generator=g, dtype=torch.float64),
        betas=torch.randn(10, generator=g, dtype=torch.float64),
        fps=fps,
        side=side,
    )


def test_validation_errors_name_the_field():
    m = make_motion()
    with pytest.raises(ValueError, match="hand_pose"):
        HandMotion(m.global_orient, m.transl, m.hand_pose[:, :14], m.betas, fps=30)
    with pytest.raises(ValueError, match="transl"):
        HandMotion(m.global_orient, m.transl[:-1], m.hand_pose, m.betas, fps=30)
    with pytest.raises(ValueError, match="fps"):
        HandMotion(m.global_orient, m.transl, m.hand_pose, m.betas, fps=0)
    with pytest.raises(ValueError, match="side"):
        HandMotion(m.global_orient, m.transl, m.hand_pose, m.betas, fps=30, side="up")
    bad = m.transl.clone()
    bad[3, 1] = float("nan")
    with pytest.raises(ValueError, match="NaN"):
        HandMotion(m.global_orient, bad, m.hand_pose, m.betas, fps=30)


def test_slice_and_clips():
    m = make_motion(T=300)
    part = m[10:50]
    assert len(part) == 40 and torch.equal(part.hand_pose, m.hand_pose[10:50])
    clips = m.clips(128)
    assert [len(c) for c in clips] == [128, 128]
    assert torch.equal(clips[1].transl, m.transl[128:256])
    assert len(m.clips(128, stride=64)) == 3
    with pytest.raises(TypeError):
        m[::2]


def test_resample_keeps_constant_speed_rotation_exact():
    m = make_motion(T=31, fps=30.0)  # orient rotates 0.02 rad per frame about z
    r = m.resample(60.0)
    assert len(r) == 61 and r.fps == 60.0
    expected = 0.01 * torch.arange(61, dtype=torch.float64)
    torch.testing.assert_close(r.global_orient[:, 2], expected, atol=1e-9, rtol=0)
    torch.testing.assert_close(r.transl[1], 0.5 * (m.transl[0] + m.transl[1]))
    torch.testing.assert_close(r.hand_pose[::2], m.hand_pose, atol=1e-9, rtol=0)


def test_retimed_plays_the_motion_at_another_speed_at_the_same_fps():
    m = make_motion(T=31, fps=30.0)  # orient rotates 0.02 rad per frame about z
    slow = m.retimed(0.5)
    assert len(slow) == 61 and slow.fps == 30.0 and slow.duration == pytest.approx(2 * m.duration)
    torch.testing.assert_close(slow.global_orient[:, 2], 0.01 * torch.arange(61, dtype=torch.float64), atol=1e-9, rtol=0)
    torch.testing.assert_close(slow.hand_pose[::2], m.hand_pose, atol=1e-9, rtol=0)
    fast = m.retimed(2.0)
    assert len(fast) == 16 and fast.fps == 30.0
    torch.testing.assert_close(fast.hand_pose, m.hand_pose[::2], atol=1e-9, rtol=0)
    torch.testing.assert_close(m.retimed(1.0).hand_pose, m.hand_pose)
    with pytest.raises(ValueError, match="speed"):
        m.retimed(0.0)


def test_resample_carries_valid_mask():
    m = make_motion(T=10)
    valid = torch.ones(10, dtype=torch.bool)
    valid[4] = False
    r = m.replace(valid=valid).resample(60.0)
    # frames 7, 8, 9 of the new rate touch source frame 4 (t = 4/30 s = 8/60 s ... 3.5..4.5)
    assert not r.valid[8] and not r.valid[7] and not r.valid[9]
    assert r.valid[6] and r.valid[10]


def test_mirror_is_an_involution_and_mirrors_geometry():
    m = make_motion(T=5)
    twice = m.mirrored().mirrored()
    torch.testing.assert_close(twice.hand_pose, m.hand_pose)
    assert m.mirrored().side == "left"
    openhand_r = load_hand_model("openhand", side="right")
    openhand_l = load_hand_model("openhand", side="left")
    j_r = m.joints(openhand_r)
    j_l = m.mirrored().joints(openhand_l)
    torch.testing.assert_close(mirror_points(j_r), j_l.to(j_r.dtype), atol=1e-6, rtol=0)
    with pytest.raises(ValueError, match="left"):
        m.joints(openhand_l)


def test_joints_match_full_mesh_path():
    model = load_hand_model("openhand")
    m = make_motion(T=4).to(torch.float32)
    out = model(m.global_orient, m.hand_pose, m.betas.expand(4, -1), m.transl)
    torch.testing.assert_close(m.joints(model), out.joints, atol=1e-6, rtol=0)
    assert m.vertices(model).shape == out.vertices.shape


def test_save_load_round_trip(tmp_path):
    m = make_motion(T=12).replace(frame_confidence=torch.linspace(0, 1, 12, dtype=torch.float64), meta={"seed": 3})
    path = tmp_path / "motion.npz"
    m.save(path, extra={"joints_cam": np.zeros((12, 21, 3))})
    back = HandMotion.load(path)
    for name in ("global_orient", "transl", "hand_pose", "betas", "valid", "frame_confidence"):
        torch.testing.assert_close(getattr(back, name), getattr(m, name))
    assert back.fps == 30.0 and back.side == "right" and back.meta == {"seed": 3}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["motion.npz"]  # no temporary left behind
    with np.load(path) as data:
        assert {"global_orient", "hand_pose", "betas", "transl", "is_right", "fps"} <= set(data.files)


def test_load_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="missing.npz"):
        HandMotion.load(tmp_path / "missing.npz")
    (tmp_path / "junk.npz").write_text("not a zip")
    with pytest.raises(ValueError, match="not a readable"):
        HandMotion.load(tmp_path / "junk.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(ValueError, match="missing keys"):
        HandMotion.load(tmp_path / "other.npz")
