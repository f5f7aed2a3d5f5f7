"""Rotation conversions and the geodesic distance (handmotion.geometry.rotations)."""

from __future__ import annotations

import math

import pytest
import torch

from handmotion.geometry import (
    axis_angle_to_quat_xyzw,
    axis_angle_to_rot6d,
    axis_angle_to_rotmat,
    geodesic_distance,
    quat_xyzw_to_axis_angle,
    quat_xyzw_to_rotmat,
    rot6d_to_axis_angle,
    rot6d_to_rotmat,
    rotmat_to_axis_angle,
    rotmat_to_quat_xyzw,
    rotmat_to_rot6d,
)

BATCH_SHAPES = [(), (5,), (2, 3)]
F64 = torch.float64


def random_axis_angle(shape: tuple[int, ...], seed: int = 0, max_angle: float = 3.0) -> torch.Tensor:
    """Axis-angles with angles uniform in (0.05, max_angle), away from the 0 / pi branches."""
    g = torch.Generator().manual_seed(seed)
    axis = torch.nn.functional.normalize(torch.randn(*shape, 3, generator=g, dtype=F64), dim=-1)
    angle = 0.05 + (max_angle - 0.05) * torch.rand(*shape, 1, generator=g, dtype=F64)
    return axis * angle


def assert_rotation(R: torch.Tensor) -> None:
    eye = torch.eye(3, dtype=R.dtype).expand_as(R)
    torch.testing.assert_close(R.transpose(-1, -2) @ R, eye, atol=1e-12, rtol=0)
    torch.testing.assert_close(torch.linalg.det(R), torch.ones(R.shape[:-2], dtype=R.dtype), atol=1e-12, rtol=0)


# ---------------------------------------------------------------- shapes and round trips


@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_every_conversion_keeps_batch_shape(shape):
    aa = random_axis_angle(shape)
    R = axis_angle_to_rotmat(aa)
    assert R.shape == (*shape, 3, 3)
    assert rotmat_to_axis_angle(R).shape == (*shape, 3)
    assert rotmat_to_rot6d(R).shape == (*shape, 6)
    assert rot6d_to_rotmat(rotmat_to_rot6d(R)).shape == (*shape, 3, 3)
    assert axis_angle_to_rot6d(aa).shape == (*shape, 6)
    assert rot6d_to_axis_angle(axis_angle_to_rot6d(aa)).shape == (*shape, 3)
    assert axis_angle_to_quat_xyzw(aa).shape == (*shape, 4)
    assert quat_xyzw_to_axis_angle(axis_angle_to_quat_xyzw(aa)).shape == (*shape, 3)
    assert rotmat_to_quat_xyzw(R).shape == (*shape, 4)
    assert quat_xyzw_to_rotmat(rotmat_to_quat_xyzw(R)).shape == (*shape, 3, 3)
    assert geodesic_distance(R, R).shape == shape


@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_round_trips_float64(shape):
    aa = random_axis_angle(shape, seed=1)
    R = axis_angle_to_rotmat(aa)
    assert_rotation(R)
    torch.testing.assert_close(rotmat_to_axis_angle(R), aa, atol=1e-12, rtol=0)
    torch.testing.assert_close(rot6d_to_rotmat(rotmat_to_rot6d(R)), R, atol=1e-12, rtol=0)
    torch.testing.assert_close(rot6d_to_axis_angle(axis_angle_to_rot6d(aa)), aa, atol=1e-12, rtol=0)
    torch.testing.assert_close(quat_xyzw_to_axis_angle(axis_angle_to_quat_xyzw(aa)), aa, atol=1e-12, rtol=0)
    torch.testing.assert_close(quat_xyzw_to_rotmat(rotmat_to_quat_xyzw(R)), R, atol=1e-12, rtol=0)
    # the two quaternion routes agree up to the sign of q
    q_from_aa, q_from_R = axis_angle_to_quat_xyzw(aa), rotmat_to_quat_xyzw(R)
    sign = torch.sign((q_from_aa * q_from_R).sum(-1, keepdim=True))
    torch.testing.assert_close(q_from_aa, sign * q_from_R, atol=1e-12, rtol=0)


def test_outputs_keep_input_dtype():
    aa = random_axis_angle((4,)).to(torch.float32)
    assert axis_angle_to_rotmat(aa).dtype == torch.float32
    assert axis_angle_to_rot6d(aa).dtype == torch.float32
    assert axis_angle_to_quat_xyzw(aa).dtype == torch.float32


def test_angle_zero_is_identity_and_back():
    zero = torch.zeros(3, dtype=F64)
    torch.testing.assert_close(axis_angle_to_rotmat(zero), torch.eye(3, dtype=F64), atol=0, rtol=0)
    torch.testing.assert_close(rotmat_to_axis_angle(torch.eye(3, dtype=F64)), zero, atol=0, rtol=0)
    torch.testing.assert_close(axis_angle_to_quat_xyzw(zero), torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=F64))
    torch.testing.assert_close(rot6d_to_axis_angle(axis_angle_to_rot6d(zero)), zero, atol=1e-15, rtol=0)


@pytest.mark.parametrize("axis", [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (1.0, -2.0, 0.5)])
def test_angle_pi_round_trip_gives_same_rotation(axis):
    """At pi, axis-angle is double valued (aa and -aa): the round trip must give the same
    rotation with angle pi, and the axis up to sign."""
    unit = torch.nn.functional.normalize(torch.tensor(axis, dtype=F64), dim=-1)
    aa = math.pi * unit
    R = axis_angle_to_rotmat(aa)
    assert_rotation(R)
    for back in (rotmat_to_axis_angle(R), quat_xyzw_to_axis_angle(axis_angle_to_quat_xyzw(aa)), rot6d_to_axis_angle(rotmat_to_rot6d(R))):
        assert torch.linalg.vector_norm(back).item() == pytest.approx(math.pi, abs=1e-7)
        assert abs(float(back @ unit)) == pytest.approx(math.pi, abs=1e-7)
        torch.testing.assert_close(axis_angle_to_rotmat(back), R, atol=1e-12, rtol=0)


def test_known_rotation_about_z():
    """+90 deg about +z maps x to y (right-handed, active rotation)."""
    R = axis_angle_to_rotmat(torch.tensor([0.0, 0.0, math.pi / 2], dtype=F64))
    torch.testing.assert_close(R @ torch.tensor([1.0, 0.0, 0.0], dtype=F64), torch.tensor([0.0, 1.0, 0.0], dtype=F64))
    q = axis_angle_to_quat_xyzw(torch.tensor([0.0, 0.0, math.pi / 2], dtype=F64))
    s = math.sqrt(0.5)
    torch.testing.assert_close(q, torch.tensor([0.0, 0.0, s, s], dtype=F64))


def test_rot6d_is_first_two_columns():
    R = axis_angle_to_rotmat(random_axis_angle((3,), seed=2))
    r6 = rotmat_to_rot6d(R)
    torch.testing.assert_close(r6[..., :3], R[..., :, 0], atol=0, rtol=0)
    torch.testing.assert_close(r6[..., 3:], R[..., :, 1], atol=0, rtol=0)


def test_rot6d_to_rotmat_orthonormalises_first_column_first():
    g = torch.Generator().manual_seed(3)
    r6 = torch.randn(7, 6, generator=g, dtype=F64)
    R = rot6d_to_rotmat(r6)
    assert_rotation(R)
    torch.testing.assert_close(R[..., :, 0], torch.nn.functional.normalize(r6[..., :3], dim=-1))
    # the second column lies in the plane of the two inputs, on the side of the second
    a2 = r6[..., 3:]
    torch.testing.assert_close((R[..., :, 2] * a2).sum(-1), torch.zeros(7, dtype=F64), atol=1e-12, rtol=0)
    assert bool(((R[..., :, 1] * a2).sum(-1) > 0).all())


def test_shape_errors_name_the_argument():
    with pytest.raises(ValueError, match=r"axis_angle: expected shape \(\.\.\., 3\), got \(2, 4\)"):
        axis_angle_to_rotmat(torch.zeros(2, 4))
    with pytest.raises(ValueError, match="rotmat"):
        rotmat_to_rot6d(torch.zeros(3, 4))
    with pytest.raises(ValueError, match="rot6d"):
        rot6d_to_rotmat(torch.zeros(5))
    with pytest.raises(ValueError, match="quat_xyzw"):
        quat_xyzw_to_rotmat(torch.zeros(3))


# ---------------------------------------------------------------- gradients


def test_gradcheck_axis_angle_conversions():
    aa = random_axis_angle((3,), seed=4).requires_grad_(True)
    assert torch.autograd.gradcheck(axis_angle_to_rotmat, (aa,))
    assert torch.autograd.gradcheck(axis_angle_to_rot6d, (aa,))
    assert torch.autograd.gradcheck(axis_angle_to_quat_xyzw, (aa,))


def test_gradcheck_inverse_conversions():
    aa = random_axis_angle((3,), seed=5)
    R = axis_angle_to_rotmat(aa).requires_grad_(True)
    assert torch.autograd.gradcheck(rotmat_to_axis_angle, (R,))
    assert torch.autograd.gradcheck(rotmat_to_quat_xyzw, (R,))
    assert torch.autograd.gradcheck(rotmat_to_rot6d, (R,))
    r6 = (axis_angle_to_rot6d(aa) + 0.1).requires_grad_(True)
    assert torch.autograd.gradcheck(rot6d_to_rotmat, (r6,))
    assert torch.autograd.gradcheck(rot6d_to_axis_angle, (r6,))
    q = axis_angle_to_quat_xyzw(aa).requires_grad_(True)
    assert torch.autograd.gradcheck(quat_xyzw_to_axis_angle, (q,))
    assert torch.autograd.gradcheck(quat_xyzw_to_rotmat, (q,))


def test_gradient_of_axis_angle_to_rotmat_finite_at_zero():
    aa = torch.zeros(3, dtype=F64, requires_grad=True)
    axis_angle_to_rotmat(aa).sum().backward()
    assert torch.isfinite(aa.grad).all()


# ---------------------------------------------------------------- geodesic distance


@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_geodesic_of_identical_rotations_is_zero(shape):
    R = axis_angle_to_rotmat(random_axis_angle(shape, seed=6))
    torch.testing.assert_close(geodesic_distance(R, R), torch.zeros(shape, dtype=F64), atol=1e-7, rtol=0)
    eye = torch.eye(3, dtype=F64)
    assert geodesic_distance(eye, eye).item() == 0.0


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-6, 1e-3, 0.7, 2.5, math.pi - 1e-3, math.pi - 1e-6, math.pi])
def test_geodesic_equals_relative_angle(angle):
    g = torch.Generator().manual_seed(7)
    Ra = axis_angle_to_rotmat(random_axis_angle((), seed=8))
    axis = torch.nn.functional.normalize(torch.randn(3, generator=g, dtype=F64), dim=-1)
    Rb = Ra @ axis_angle_to_rotmat(angle * axis)
    assert geodesic_distance(Ra, Rb).item() == pytest.approx(angle, abs=1e-9)
    assert geodesic_distance(Rb, Ra).item() == pytest.approx(angle, abs=1e-9)


@pytest.mark.parametrize("angle", [0.0, 1e-10, 1e-7, 1e-4, 1.0, math.pi - 1e-4, math.pi - 1e-7])
def test_geodesic_gradient_finite_near_zero_and_pi(angle):
    """d(angle)/d(axis-angle) of geodesic(I, exp(aa)) is the unit axis, also at small angles;
    at exactly 0 the (sub)gradient must be finite."""
    axis = torch.nn.functional.normalize(torch.tensor([0.3, -0.5, 0.8], dtype=F64), dim=-1)
    aa = (angle * axis).requires_grad_(True)
    d = geodesic_distance(torch.eye(3, dtype=F64), axis_angle_to_rotmat(aa))
    (grad,) = torch.autograd.grad(d, aa)
    assert torch.isfinite(grad).all()
    if angle > 0:
        torch.testing.assert_close(grad, axis, atol=1e-5, rtol=0)


def test_geodesic_gradient_wrt_rotmats_finite_for_identical_inputs():
    R = axis_angle_to_rotmat(random_axis_angle((4,), seed=9)).requires_grad_(True)
    (grad,) = torch.autograd.grad(geodesic_distance(R, R.detach()).sum(), R)
    assert torch.isfinite(grad).all()


def test_gradcheck_geodesic():
    Ra = axis_angle_to_rotmat(random_axis_angle((3,), seed=10)).requires_grad_(True)
    Rb = axis_angle_to_rotmat(random_axis_angle((3,), seed=11)).requires_grad_(True)
    assert torch.autograd.gradcheck(geodesic_distance, (Ra, Rb))
