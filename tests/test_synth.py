"""The procedural hand motion generator (handmotion.motion.synth) and its posture library."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from handmotion.hand.anatomy import FINGER_ROWS, ROM_LIMITS, axis_angle_to_anatomical, joint_axes, rom_violation
from handmotion.motion.postures import FINGERS, POSTURE_NAMES, posture_angles, posture_library
from handmotion.motion.synth import SynthConfig, default_axes, generate_clips, generate_motion, min_jerk

FPS = 30.0
DEG = np.pi / 180


@pytest.fixture(scope="module")
def axes() -> torch.Tensor:
    """Anatomical axes of a simple right-hand rest skeleton in the openhand orientation
    (fingers along -x, palm facing -y, thumb on +z), so the tests do not need the asset."""
    joints = np.zeros((16, 3))
    for first, (x, z) in zip((1, 4, 7, 10), ((-0.09, 0.02), (-0.095, 0.0), (-0.08, -0.035), (-0.09, -0.018))):
        for k in range(3):
            joints[first + k] = (x - 0.03 * k, 0.0, z)
    for k in range(3):
        joints[13 + k] = (-0.02 - 0.025 * k, -0.01, 0.03 + 0.02 * k)
    return joint_axes(torch.from_numpy(joints))


def _angles(motion, axes) -> np.ndarray:
    return axis_angle_to_anatomical(motion.hand_pose.double(), axes).numpy()


def _arrays(motion) -> dict[str, np.ndarray]:
    return {k: getattr(motion, k).numpy() for k in ("global_orient", "transl", "hand_pose", "betas")}


def test_min_jerk_profile():
    tau = np.linspace(0, 1, 101)
    s = min_jerk(tau)
    assert s[0] == 0 and s[-1] == pytest.approx(1.0)
    assert np.all(np.diff(s) >= 0)
    assert min_jerk(np.array(0.5)) == pytest.approx(0.5)


def test_posture_library_in_rom_and_named():
    lib = posture_library()
    assert lib.shape == (len(POSTURE_NAMES), 15, 3)
    assert np.all(lib >= ROM_LIMITS[..., 0]) and np.all(lib <= ROM_LIMITS[..., 1])
    fist, flat = posture_angles("fist"), posture_angles("flat")
    mcp = [FINGER_ROWS[f][0] for f in FINGERS]
    assert np.all(fist[mcp, 0] > 80 * DEG) and np.all(flat == 0)
    for n in range(1, 5):  # counting: the first n fingers extended, the rest curled
        count = posture_angles(f"count_{n}")
        extended = count[mcp, 0] < 10 * DEG
        assert extended.tolist() == [k < n for k in range(4)]
    pip, dip = FINGER_ROWS["middle"][1:]
    assert fist[dip, 0] == pytest.approx(2 / 3 * fist[pip, 0])
    assert posture_angles("fist", dip_pip_ratio=0.5)[dip, 0] == pytest.approx(0.5 * fist[pip, 0])
    with pytest.raises(ValueError, match="unknown posture"):
        posture_angles("vulcan_salute")


def test_deterministic_for_a_seed(axes):
    a, b = generate_motion(100, 7, axes=axes), generate_motion(100, 7, axes=axes)
    c = generate_motion(100, 8, axes=axes)
    for key, value in _arrays(a).items():
        np.testing.assert_array_equal(value, _arrays(b)[key])
        assert not np.array_equal(value, _arrays(c)[key]), key
    assert a.meta == b.meta


def test_clips_reproducible_and_independent_of_count(axes):
    clips = generate_clips(4, 3, num_frames=64, axes=axes)
    more = generate_clips(6, 3, num_frames=64, axes=axes)
    child = np.random.SeedSequence(3).spawn(4)[2]
    single = generate_motion(64, child, axes=axes)
    for k in range(4):
        np.testing.assert_array_equal(clips[k].hand_pose.numpy(), more[k].hand_pose.numpy())
    np.testing.assert_array_equal(clips[2].hand_pose.numpy(), single.hand_pose.numpy())
    assert not np.array_equal(clips[0].hand_pose.numpy(), clips[1].hand_pose.numpy())


def test_shapes_fps_and_meta(axes):
    m = generate_motion(50, 1, fps=60.0, axes=axes)
    assert m.hand_pose.shape == (50, 15, 3) and m.global_orient.shape == (50, 3) and m.transl.shape == (50, 3)
    assert m.betas.shape == (10,) and m.fps == 60.0 and m.side == "right" and m.hand_pose.dtype == torch.float32
    assert m.meta["seed"] == 1 and m.meta["postures"]
    json.dumps(m.meta)  # the file format stores meta as JSON
    assert generate_motion(1, 1, axes=axes).num_frames == 1
    clips = generate_clips(3, 0, num_frames=20, axes=axes)
    assert len(clips) == 3 and all(c.num_frames == 20 for c in clips)


def test_angles_within_rom(axes):
    for clip in generate_clips(40, 11, num_frames=128, axes=axes):
        assert float(rom_violation(torch.from_numpy(_angles(clip, axes))).max()) < 1e-5


def test_smooth_no_jumps(axes):
    """Per-frame changes and accelerations stay within what the config's speed cap,
    duration floor, drift and tremor allow (Flash & Hogan peak speed/acceleration)."""
    c = SynthConfig()
    lag = 1 - c.digit_lag_fraction
    drift_speed = (1 + c.dip_pip_ratio) * 2 * np.pi * c.drift_frequency_hz[1] * np.sqrt(2 * c.sinusoid_components) * c.drift_deg * DEG
    tremor_speed = 2 * np.pi * c.tremor_frequency_hz[1] * c.tremor_amplitude_deg * DEG
    speed_bound = c.peak_speed_max_rad_s / lag + drift_speed + tremor_speed
    accel_bound = (
        10 / np.sqrt(3) / 1.875 * c.peak_speed_max_rad_s / (lag**2 * c.transition_duration_range_s[0])
        + (2 * np.pi * c.tremor_frequency_hz[1]) ** 2 * c.tremor_amplitude_deg * DEG
    )
    max_speed = max_accel = 0.0
    for clip in generate_clips(40, 5, num_frames=128, axes=axes):
        q = _angles(clip, axes)
        max_speed = max(max_speed, np.abs(np.diff(q, axis=0)).max() * FPS)
        max_accel = max(max_accel, np.abs(np.diff(q, 2, axis=0)).max() * FPS**2)
    assert max_speed < speed_bound
    assert max_accel < accel_bound
    assert max_speed > 1.0  # the hand does move


def test_tremor_in_spectrum_below_a_degree(axes):
    config = SynthConfig(drift_deg=0.0)
    m = generate_motion(256, 2, axes=axes, config=config, postures=["rest"])
    q = _angles(m, axes)[:, :, 0]  # flexion, (T, 15)
    q = q - q.mean(0)
    amplitude = 2 * np.abs(np.fft.rfft(q, axis=0)) / q.shape[0]
    freqs = np.fft.rfftfreq(q.shape[0], 1 / FPS)
    peak_hz = freqs[amplitude.sum(1).argmax()]
    assert 8.0 <= peak_hz <= 12.0
    assert m.meta["tremor_hz"] == pytest.approx(peak_hz, abs=FPS / 256)
    assert 0.02 * DEG < np.abs(q).max() < 1.0 * DEG
    quiet = generate_motion(256, 2, axes=axes, config=dataclasses.replace(config, tremor_amplitude_deg=0.0), postures=["rest"])
    assert np.abs(np.diff(_angles(quiet, axes), axis=0)).max() < 1e-6


def test_forced_postures_reached(axes):
    fist = posture_angles("fist")
    exact = generate_motion(90, 4, axes=axes, config=SynthConfig(drift_deg=0.0), postures=["flat", "fist"])
    q = _angles(exact, axes)
    assert exact.meta["postures"] == ["flat", "fist"]
    assert np.abs(q[-1, :, 0] - fist[:, 0]).max() < 0.5 * DEG  # tremor only
    assert np.abs(q[0, :, 0]).max() < (SynthConfig().rom_margin_deg + 0.5) * DEG  # starts flat (kept inside ROM)
    drifting = _angles(generate_motion(90, 4, axes=axes, postures=["flat", "fist"]), axes)
    assert np.abs(drifting[-1, :, 0] - fist[:, 0]).mean() < 4 * DEG
    with pytest.raises(ValueError, match="postures"):
        generate_motion(10, 0, axes=axes, postures=["fist", "jazz_hands"])


def test_dip_follows_pip_by_two_thirds(axes):
    q = np.concatenate([_angles(c, axes) for c in generate_clips(30, 9, axes=axes)])
    rows = [FINGER_ROWS[f] for f in FINGERS]
    pip = q[:, [r[1] for r in rows], 0].ravel()
    dip = q[:, [r[2] for r in rows], 0].ravel()
    slope = (pip * dip).sum() / (pip * pip).sum()
    assert slope == pytest.approx(2 / 3, abs=0.08)


def test_enslaving_couples_neighbours(axes):
    """Single-finger moves drag the neighbours: stronger enslaving, stronger
    index-middle flexion velocity correlation."""
    def neighbour_corr(fraction):
        config = SynthConfig(enslaving_fraction=fraction, single_finger_probability=0.7, blend_probability=0.0)
        q = np.concatenate([np.diff(_angles(c, axes), axis=0) for c in generate_clips(30, 6, config=config, axes=axes)])
        return np.corrcoef(q[:, FINGER_ROWS["index"][0], 0], q[:, FINGER_ROWS["middle"][0], 0])[0, 1]

    assert neighbour_corr(0.3) > neighbour_corr(0.0) + 0.05


def test_wrist_motion_and_shape(axes):
    clips = generate_clips(30, 12, num_frames=200, axes=axes)
    orient = np.concatenate([c.global_orient.numpy() for c in clips])
    transl = np.concatenate([c.transl.numpy() for c in clips])
    c = SynthConfig()
    assert 0.5 * c.wrist_orient_deg * DEG < orient.std() < 1.5 * c.wrist_orient_deg * DEG
    assert 0.5 * c.wrist_transl_m < transl.std() < 1.5 * c.wrist_transl_m
    assert np.abs(transl.mean(0)).max() < 0.5 * c.wrist_transl_m  # hand-centred
    betas = np.stack([c.betas.numpy() for c in clips])
    assert 0.6 < betas.std() < 1.4 and not np.array_equal(betas[0], betas[1])
    flat = generate_motion(10, 0, axes=axes, config=SynthConfig(sample_betas=False))
    assert torch.all(flat.betas == 0)


def test_config_validation():
    with pytest.raises(ValueError, match="hold_range_s"):
        SynthConfig(hold_range_s=(0.5, 0.1))
    with pytest.raises(ValueError, match="probability"):
        SynthConfig(blend_probability=0.8, single_finger_probability=0.5)
    with pytest.raises(ValueError, match="num_frames"):
        generate_motion(0, 0, axes=torch.eye(3).expand(15, 3, 3))


def test_default_axes_are_the_openhand_model():
    """Without ``axes`` the generator uses the built-in model's mean-shape axes."""
    from handmotion.hand import load_hand_model

    model = load_hand_model("openhand").to(torch.float64)
    expected = joint_axes(model.rest_joints(torch.zeros(1, model.num_betas, dtype=torch.float64))[0])
    torch.testing.assert_close(default_axes(), expected)
    m = generate_motion(20, 3)
    np.testing.assert_array_equal(m.hand_pose.numpy(), generate_motion(20, 3, axes=expected).hand_pose.numpy())
    assert float(rom_violation(axis_angle_to_anatomical(m.hand_pose.double(), expected)).max()) < 1e-5
