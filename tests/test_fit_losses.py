"""Loss terms of the fitting objective on small analytic cases."""

from __future__ import annotations

import math

import pytest
import torch

from handmotion.fit import losses
from handmotion.geometry.rotations import axis_angle_to_rotmat

K = torch.tensor([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]], dtype=torch.float64)


def test_geman_mcclure_limits():
    r2 = torch.tensor([0.0, 1e-6, 1e8], dtype=torch.float64)
    gm = losses.geman_mcclure(r2, sigma=40.0)
    assert gm[0] == 0
    torch.testing.assert_close(gm[1], r2[1], rtol=1e-6, atol=0)  # quadratic near 0
    assert 1599.9 < float(gm[2]) < 1600.0  # saturates at sigma^2


def test_reprojection_loss_value_and_masking():
    joints = torch.zeros(2, 21, 3, dtype=torch.float64)
    joints[..., 2] = 1.0  # every joint on the optical axis at 1 m -> projects to (320, 240)
    kp = torch.full((2, 21, 2), 0.0, dtype=torch.float64)
    kp[..., 0], kp[..., 1] = 323.0, 244.0  # 5 px off
    conf = torch.ones(2, 21, dtype=torch.float64)
    conf[1] = 0.0  # frame 1 has no evidence
    loss = losses.keypoint_reprojection_loss(joints, kp, conf, K, sigma_px=40.0)
    expected = 21 * 1600.0 * 25.0 / (1600.0 + 25.0)  # mean over the one frame with evidence
    assert math.isclose(float(loss), expected, rel_tol=1e-12)


def test_zero_confidence_frame_gets_no_gradient():
    joints = (torch.rand(3, 21, 3, dtype=torch.float64) * 0.1 + torch.tensor([0.0, 0.0, 0.5], dtype=torch.float64)).requires_grad_(True)
    kp = torch.rand(3, 21, 2, dtype=torch.float64) * 100 + 200
    conf = torch.ones(3, 21, dtype=torch.float64)
    conf[1] = 0.0
    conf[2, :5] = 0.0
    losses.keypoint_reprojection_loss(joints, kp, conf, K, 40.0).backward()
    assert torch.count_nonzero(joints.grad[1]) == 0
    assert torch.count_nonzero(joints.grad[2, :5]) == 0
    assert torch.count_nonzero(joints.grad[0]) > 0


def test_orientation_and_translation_data_terms():
    aa = torch.zeros(4, 3, dtype=torch.float64)
    aa[:, 2] = torch.tensor([0.1, 0.2, 0.3, 0.4], dtype=torch.float64)
    R = axis_angle_to_rotmat(aa)
    R0 = axis_angle_to_rotmat(torch.zeros(4, 3, dtype=torch.float64))
    mask = torch.tensor([True, True, False, False])
    loss = losses.orientation_data_loss(R, R0, mask)
    assert math.isclose(float(loss), (0.1**2 + 0.2**2) / 2, rel_tol=1e-9)
    t = torch.tensor([[0.0, 0.0, 0.0], [0.0, 0.0, 0.02]], dtype=torch.float64)
    assert math.isclose(float(losses.translation_data_loss(t, torch.zeros(2, 3, dtype=torch.float64), None)), 0.0002, rel_tol=1e-12)


def test_smoothness_terms_scale_with_fps():
    aa = torch.zeros(5, 3, dtype=torch.float64)
    aa[:, 0] = 0.01 * torch.arange(5, dtype=torch.float64)  # 0.01 rad per frame
    R = axis_angle_to_rotmat(aa)
    assert math.isclose(float(losses.rotation_smoothness_loss(R, rate=30.0)), 0.5 * (0.3**2), rel_tol=1e-9)
    t = torch.zeros(3, 3, dtype=torch.float64)
    t[:, 1] = torch.tensor([0.0, 0.01, 0.02], dtype=torch.float64)  # 0.3 m/s at 30 fps
    assert math.isclose(float(losses.translation_smoothness_loss(t, rate=30.0)), 0.5 * 0.09, rel_tol=1e-9)
    assert float(losses.translation_smoothness_loss(t[:1], rate=30.0)) == 0.0


def test_translation_acceleration_is_free_at_constant_velocity():
    # constant velocity, on a regular and on an irregular time base: no cost
    times = torch.tensor([0.0, 0.1, 0.3, 0.35, 0.5], dtype=torch.float64)
    t = torch.zeros(5, 3, dtype=torch.float64)
    t[:, 0] = 2.0 * times  # 2 m/s
    assert float(losses.translation_acceleration_loss(t, rate=1.0 / torch.diff(times))) < 1e-20
    t_reg = torch.zeros(4, 3, dtype=torch.float64)
    t_reg[:, 2] = 0.01 * torch.arange(4, dtype=torch.float64)
    assert float(losses.translation_acceleration_loss(t_reg, rate=30.0)) < 1e-20
    # one frame displaced by d at 30 fps: second differences d, -2d, d (times fps^2), mean over 3 interior frames
    t_jit = torch.zeros(5, 3, dtype=torch.float64)
    t_jit[2, 1] = 0.001
    expected = 0.5 * (900 * 0.001) ** 2 * (1 + 4 + 1) / 3
    assert math.isclose(float(losses.translation_acceleration_loss(t_jit, rate=30.0)), expected, rel_tol=1e-9)
    # per-pair rates equal to the frame rate give the same number
    assert math.isclose(float(losses.translation_acceleration_loss(t_jit, rate=torch.full((4,), 30.0))), expected,
                        rel_tol=1e-9)
    assert float(losses.translation_acceleration_loss(t_jit[:2], rate=30.0)) == 0.0


def test_rotation_acceleration_is_free_at_constant_angular_velocity():
    # a hand turning at a constant 3 rad/s about a tilted axis from a tilted start: no cost,
    # on a regular and an irregular time base
    times = torch.tensor([0.0, 0.05, 0.12, 0.15, 0.25], dtype=torch.float64)
    axis = torch.tensor([1.0, 2.0, -0.5], dtype=torch.float64)
    axis = axis / axis.norm()
    start = axis_angle_to_rotmat(torch.tensor([0.3, -1.2, 0.4], dtype=torch.float64))
    R = axis_angle_to_rotmat(3.0 * times[:, None] * axis) @ start
    assert float(losses.rotation_acceleration_loss(R, rate=1.0 / torch.diff(times))) < 1e-9  # 0.5 (4.5e-5 rad/s^2)^2
    R_reg = axis_angle_to_rotmat(0.1 * torch.arange(6, dtype=torch.float64)[:, None] * axis) @ start
    assert float(losses.rotation_acceleration_loss(R_reg, rate=30.0)) < 1e-12


def test_rotation_acceleration_value():
    # theta_t = alpha (t / fps)^2 / 2 about z: the steps' angles grow by alpha / fps^2 per
    # frame, so the angular acceleration is alpha
    fps, alpha = 30.0, 20.0
    t = torch.arange(8, dtype=torch.float64) / fps
    aa = torch.zeros(8, 3, dtype=torch.float64)
    aa[:, 2] = 0.5 * alpha * t**2
    value = float(losses.rotation_acceleration_loss(axis_angle_to_rotmat(aa), rate=fps))
    assert math.isclose(value, 0.5 * alpha**2, rel_tol=1e-6)
    # per-pair rates equal to the frame rate give the same number; a turn that stops costs
    assert math.isclose(float(losses.rotation_acceleration_loss(axis_angle_to_rotmat(aa), rate=torch.full((7,), fps))),
                        value, rel_tol=1e-12)
    # one frame turned by 0.01 rad about x: its velocity changes 0.01 fps, -0.02 fps, 0.01 fps per step
    jit = torch.zeros(5, 3, dtype=torch.float64)
    jit[2, 0] = 0.01
    expected = 0.5 * (0.01 * fps**2) ** 2 * (1 + 4 + 1) / 3
    assert math.isclose(float(losses.rotation_acceleration_loss(axis_angle_to_rotmat(jit), rate=fps)), expected,
                        rel_tol=1e-6)
    assert float(losses.rotation_acceleration_loss(axis_angle_to_rotmat(jit[:2]), rate=fps)) == 0.0


def test_rotation_acceleration_averages_over_joints():
    # a (T, J, 3, 3) local pose: the mean over joints of each joint's own value
    # (stage 2's pose acceleration term, LossWeights.pose_accel)
    fps = 30.0
    t = torch.arange(6, dtype=torch.float64) / fps
    aa = torch.zeros(6, 2, 3, dtype=torch.float64)
    aa[:, 0, 2] = 0.5 * 20.0 * t**2  # 20 rad/s^2 about z
    aa[:, 1, 0] = 1.5 * t  # constant 1.5 rad/s about x: free
    value = float(losses.rotation_acceleration_loss(axis_angle_to_rotmat(aa), rate=fps))
    assert math.isclose(value, 0.5 * (0.5 * 20.0**2), rel_tol=1e-6)
    per_joint = [float(losses.rotation_acceleration_loss(axis_angle_to_rotmat(aa[:, j]), rate=fps)) for j in range(2)]
    assert math.isclose(value, sum(per_joint) / 2, rel_tol=1e-12)


def test_shape_prior():
    assert float(losses.shape_prior_loss(torch.tensor([3.0, 4.0] + [0.0] * 8))) == 25.0


def test_landmark3d_loss_is_origin_free_robust_and_confidence_masked():
    from handmotion.fit.losses import landmark3d_loss

    g = torch.Generator().manual_seed(0)
    joints = torch.randn(4, 21, 3, generator=g, dtype=torch.float64) * 0.05
    conf = torch.ones(4, 21, dtype=torch.float64)
    shifted = joints + torch.tensor([0.3, -0.1, 0.5], dtype=torch.float64)  # landmarks with another origin
    assert float(landmark3d_loss(joints, shifted, conf, 0.01)) == pytest.approx(0.0, abs=1e-20)
    moved = shifted.clone()
    moved[:, 5] += torch.tensor([0.002, 0.0, 0.0], dtype=torch.float64)
    small = float(landmark3d_loss(joints, moved, conf, 0.01))
    # 2 mm on one joint: the centroids shift by 2/21 mm, the residual is close to 2 mm there
    assert small == pytest.approx(0.002**2 * (20 / 21), rel=0.1)
    far = moved.clone()
    far[:, 5] += torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64)
    # each joint saturates at sigma^2 (the centroid is not robust: a gross outlier moves it for all)
    assert 0.002**2 < float(landmark3d_loss(joints, far, conf, 0.01)) < 21 * 0.01**2
    conf[:, 5] = 0.0  # a joint without confidence gives no gradient and no cost
    j = joints.clone().requires_grad_(True)
    loss = landmark3d_loss(j, far, conf, 0.01)
    loss.backward()
    assert float(loss.detach()) == pytest.approx(0.0, abs=1e-20) and float(j.grad[:, 5].abs().max()) == 0.0
