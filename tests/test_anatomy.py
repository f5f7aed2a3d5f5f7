"""Anatomical joint angles: axes, the linear map to axis-angle, range of motion."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from handmotion.hand import load_hand_model
from handmotion.hand.anatomy import (
    ANGLE_NAMES,
    FINGER_ROWS,
    ROM_LIMITS,
    anatomical_to_axis_angle,
    axis_angle_to_anatomical,
    joint_axes,
    rom_violation,
)
from handmotion.hand.joints import OPENPOSE_JOINT_NAMES

TIP = {name: OPENPOSE_JOINT_NAMES.index(f"{name}_tip") for name in ("thumb", "index", "middle", "ring", "pinky")}


@pytest.fixture(scope="module")
def model():
    return load_hand_model("openhand").to(torch.float64)


@pytest.fixture(scope="module")
def rest(model) -> torch.Tensor:
    return model.rest_joints(torch.zeros(model.num_betas, dtype=torch.float64))


@pytest.fixture(scope="module")
def axes(rest) -> torch.Tensor:
    return joint_axes(rest)


def _tips(model, angles: torch.Tensor, axes: torch.Tensor) -> torch.Tensor:
    pose = anatomical_to_axis_angle(angles, axes)
    return model.joints_only(torch.zeros(3, dtype=torch.float64), pose)


def _angles(finger: str, k: int, values: tuple[float, float, float]) -> torch.Tensor:
    angles = torch.zeros(15, 3, dtype=torch.float64)
    angles[FINGER_ROWS[finger][k]] = torch.deg2rad(torch.tensor(values, dtype=torch.float64))
    return angles


@pytest.mark.parametrize("batch", [(), (5,), (2, 3)])
def test_round_trip_is_exact_for_any_batch(axes, batch) -> None:
    g = torch.Generator().manual_seed(0)
    angles = torch.randn(*batch, 15, 3, generator=g, dtype=torch.float64)
    aa = anatomical_to_axis_angle(angles, axes)
    assert aa.shape == (*batch, 15, 3)
    torch.testing.assert_close(axis_angle_to_anatomical(aa, axes), angles, atol=1e-12, rtol=0)
    aa2 = torch.randn(*batch, 15, 3, generator=g, dtype=torch.float64)
    torch.testing.assert_close(anatomical_to_axis_angle(axis_angle_to_anatomical(aa2, axes), axes), aa2, atol=1e-12, rtol=0)


def test_axes_are_orthonormal_right_handed_with_twist_along_the_bone(rest, axes) -> None:
    assert axes.shape == (15, 3, 3)
    eye = torch.eye(3, dtype=torch.float64).expand(15, 3, 3)
    torch.testing.assert_close(axes.transpose(-1, -2) @ axes, eye, atol=1e-12, rtol=0)
    torch.testing.assert_close(torch.linalg.det(axes), torch.ones(15, dtype=torch.float64), atol=1e-12, rtol=0)
    # twist = child - joint (index1 -> index2) and the parent bone for a distal joint (index3)
    bone = rest[2] - rest[1]
    torch.testing.assert_close(axes[0, :, 2], bone / bone.norm())
    bone = rest[3] - rest[2]
    torch.testing.assert_close(axes[2, :, 2], bone / bone.norm())


def test_axes_batch_and_dtype_follow_input(rest) -> None:
    g = torch.Generator().manual_seed(1)
    batch = rest.float().expand(4, 16, 3) + 1e-3 * torch.randn(4, 16, 3, generator=g)
    axes = joint_axes(batch)
    assert axes.shape == (4, 15, 3, 3) and axes.dtype == torch.float32
    with pytest.raises(ValueError, match="rest_joints"):
        joint_axes(rest[:15])
    with pytest.raises(ValueError, match="angles"):
        anatomical_to_axis_angle(torch.zeros(14, 3), axes[0])


def test_finger_flexion_is_about_plus_z_and_curls_toward_the_palm(model, axes) -> None:
    for finger in ("index", "middle", "ring", "pinky"):
        for row in FINGER_ROWS[finger]:
            assert axes[row, 2, 0] > 0.95, f"{finger} flexion axis {axes[row, :, 0]} is not ~ +z"
    rest_tip = _tips(model, torch.zeros(15, 3, dtype=torch.float64), axes)[TIP["index"]]
    flexed_tip = _tips(model, _angles("index", 0, (60.0, 0.0, 0.0)), axes)[TIP["index"]]
    assert flexed_tip[1] - rest_tip[1] < -0.05  # palm side is -y: the fingertip drops > 5 cm
    abducted_tip = _tips(model, _angles("index", 0, (0.0, 20.0, 0.0)), axes)[TIP["index"]]
    assert abducted_tip[2] - rest_tip[2] > 0.02  # radial (thumb) side is +z


def test_thumb_axes_give_opposition(model, axes) -> None:
    rest_tip = _tips(model, torch.zeros(15, 3, dtype=torch.float64), axes)[TIP["thumb"]]
    flexed = _tips(model, _angles("thumb", 0, (40.0, 0.0, 0.0)), axes)[TIP["thumb"]]
    assert flexed[2] - rest_tip[2] < -0.03  # CMC flexion sweeps toward the little finger
    abducted = _tips(model, _angles("thumb", 0, (0.0, 40.0, 0.0)), axes)[TIP["thumb"]]
    assert abducted[1] - rest_tip[1] < -0.03  # palmar abduction leaves the palm plane
    # a pinch posture inside the range of motion brings the thumb and index tips together
    angles = _angles("index", 0, (45.0, 0.0, 0.0)) + _angles("index", 1, (45.0, 0.0, 0.0))
    angles += _angles("index", 2, (25.0, 0.0, 0.0)) + _angles("thumb", 0, (30.0, 10.0, 0.0))
    angles += _angles("thumb", 1, (15.0, 0.0, 0.0))
    assert float(rom_violation(angles).max()) == 0.0
    joints = _tips(model, angles, axes)
    assert float((joints[TIP["thumb"]] - joints[TIP["index"]]).norm()) < 0.01


def test_rom_limits_ordered_and_from_the_facts_sheet() -> None:
    assert ROM_LIMITS.shape == (15, len(ANGLE_NAMES), 2) and ROM_LIMITS.dtype == np.float64
    assert (ROM_LIMITS[..., 0] < ROM_LIMITS[..., 1]).all()
    assert (ROM_LIMITS[..., 0] <= 0).all() and (ROM_LIMITS[..., 1] >= 0).all()  # the flat hand is inside
    deg = np.rad2deg(ROM_LIMITS)
    np.testing.assert_allclose(deg[FINGER_ROWS["index"][0], 0], (-45, 90))  # Eaton MCP
    np.testing.assert_allclose(deg[FINGER_ROWS["middle"][1], 0], (0, 100))  # Eaton PIP
    np.testing.assert_allclose(deg[FINGER_ROWS["ring"][2], 0], (0, 80))  # Eaton DIP
    np.testing.assert_allclose(deg[FINGER_ROWS["thumb"][1], 0], (-10, 55))  # Eaton thumb MCP
    np.testing.assert_allclose(deg[FINGER_ROWS["thumb"][2], 0], (-15, 80))  # Eaton thumb IP
    with pytest.raises(ValueError):
        ROM_LIMITS[0, 0, 0] = 1.0  # read-only


def test_rom_violation_is_distance_outside_the_range() -> None:
    limits = torch.tensor(ROM_LIMITS)
    inside = limits.mean(-1)
    assert torch.equal(rom_violation(inside), torch.zeros(15, 3, dtype=torch.float64))
    angles = inside.clone()
    angles[0, 0] = limits[0, 0, 1] + 0.2
    angles[4, 1] = limits[4, 1, 0] - 0.1
    v = rom_violation(angles.expand(2, 15, 3))
    assert v.shape == (2, 15, 3)
    expected = torch.zeros(15, 3, dtype=torch.float64)
    expected[0, 0], expected[4, 1] = 0.2, 0.1
    torch.testing.assert_close(v[1], expected)
    assert rom_violation(angles.float()).dtype == torch.float32
