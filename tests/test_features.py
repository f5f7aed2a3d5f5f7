"""Prior input features: shapes, named slices, analytic cases, normalisation."""

from __future__ import annotations

import math

import pytest
import torch

from handmotion.geometry.rotations import axis_angle_to_rotmat, rotmat_to_rot6d
from handmotion.hand.joints import MANO_JOINT_NAMES
from handmotion.motion.features import (
    FEATURE_LAYOUT,
    feature_stats,
    motion_features,
    normalize_features,
    wrist_relative_fk,
)


def _rest_joints(seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.randn(16, 3, generator=g, dtype=torch.float64) * 0.04 + torch.tensor([0.1, 0.0, 0.0], dtype=torch.float64)


def _random_pose(shape: tuple[int, ...], seed: int = 1) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.randn(*shape, 15, 3, generator=g, dtype=torch.float64) * 0.4


def test_layout_slices_cover_channels_without_overlap():
    layout = FEATURE_LAYOUT
    blocks = [layout.position, layout.velocity, layout.rot6d, layout.angular_velocity]
    covered = sorted(i for s in blocks for i in range(*s.indices(layout.channels_per_joint)))
    assert covered == list(range(15))
    assert layout.num_channels == 240 and layout.num_joints == len(MANO_JOINT_NAMES)


@pytest.mark.parametrize("batch", [(), (3,), (2, 2)])
def test_shapes(batch):
    feats = motion_features(_random_pose((*batch, 7)), _rest_joints())
    assert feats.shape == (*batch, 7, 16, 15)


def test_zero_motion_gives_zero_velocities_and_identity_wrist():
    pose = _random_pose((2, 1)).expand(2, 6, 15, 3)
    feats = motion_features(pose, _rest_joints())
    assert torch.equal(feats[..., FEATURE_LAYOUT.velocity], torch.zeros_like(feats[..., FEATURE_LAYOUT.velocity]))
    assert feats[..., FEATURE_LAYOUT.angular_velocity].abs().max() == 0
    # wrist: at the origin, identity rotation
    wrist = feats[..., 0, :]
    assert torch.equal(wrist[..., FEATURE_LAYOUT.position], torch.zeros(2, 6, 3, dtype=torch.float64))
    eye6 = rotmat_to_rot6d(torch.eye(3, dtype=torch.float64))
    torch.testing.assert_close(wrist[..., FEATURE_LAYOUT.rot6d], eye6.expand(2, 6, 6))


def test_flat_hand_positions_are_rest_joints_relative_to_wrist():
    rest = _rest_joints()
    feats = motion_features(torch.zeros(4, 15, 3, dtype=torch.float64), rest)
    torch.testing.assert_close(feats[0, :, FEATURE_LAYOUT.position], rest - rest[0])


def test_constant_angular_velocity_about_one_joint():
    """index1 turning about +z at omega rad/s: it and its children rotate at omega, others not."""
    omega, fps, num_frames = 1.5, 30.0, 10
    t = torch.arange(num_frames, dtype=torch.float64) / fps
    pose = torch.zeros(num_frames, 15, 3, dtype=torch.float64)
    pose[:, 0, 2] = omega * t  # hand_pose row 0 = index1 (joint 1)
    feats = motion_features(pose, _rest_joints(), fps)
    ang = feats[..., FEATURE_LAYOUT.angular_velocity]
    expected = torch.tensor([0.0, 0.0, omega], dtype=torch.float64)
    for joint in ("index1", "index2", "index3"):
        torch.testing.assert_close(ang[:, MANO_JOINT_NAMES.index(joint)], expected.expand(num_frames, 3))
    assert ang[:, MANO_JOINT_NAMES.index("middle1")].abs().max() < 1e-12
    # linear velocity of index2: finite difference of its position, |v| = omega * bone length (chord)
    rest = _rest_joints()
    j = MANO_JOINT_NAMES.index("index2")
    bone = (rest[j] - rest[MANO_JOINT_NAMES.index("index1")])
    bone_xy = torch.linalg.vector_norm(bone[:2])
    speed = torch.linalg.vector_norm(feats[1:, j, FEATURE_LAYOUT.velocity], dim=-1)
    chord = 2 * bone_xy * math.sin(omega / fps / 2) * fps
    torch.testing.assert_close(speed, chord.expand(num_frames - 1))


def test_rot6d_block_is_global_rotation():
    pose = _random_pose((5,))
    rest = _rest_joints()
    _, global_rot = wrist_relative_fk(axis_angle_to_rotmat(pose), rest)
    feats = motion_features(pose, rest)
    torch.testing.assert_close(feats[..., FEATURE_LAYOUT.rot6d], rotmat_to_rot6d(global_rot))


def test_stats_and_normalisation():
    feats = motion_features(_random_pose((8, 12)), _rest_joints())
    mean, std = feature_stats(feats)
    assert mean.shape == std.shape == (16, 15)
    # the wrist's position is constant: std replaced by 1, normalises to 0
    assert torch.equal(std[0, FEATURE_LAYOUT.position], torch.ones(3, dtype=torch.float64))
    normed = normalize_features(feats, mean, std)
    flat = normed.reshape(-1, 16, 15)
    torch.testing.assert_close(flat.mean(0), torch.zeros(16, 15, dtype=torch.float64), atol=1e-10, rtol=0)
    varying = feature_stats(feats)[1] != 1
    torch.testing.assert_close(flat.std(0, unbiased=False)[varying], torch.ones(int(varying.sum()), dtype=torch.float64))


def test_bad_shapes_raise():
    with pytest.raises(ValueError, match="hand_pose"):
        motion_features(torch.zeros(5, 16, 3), _rest_joints())
    with pytest.raises(ValueError, match="at least 2 frames"):
        motion_features(torch.zeros(1, 15, 3, dtype=torch.float64), _rest_joints())
