"""SLERP, gap filling and resampling (handmotion.geometry.interpolate)."""

from __future__ import annotations

import math

import pytest
import torch

from handmotion.geometry import (
    axis_angle_to_rotmat,
    fill_gaps_axis_angle,
    fill_gaps_linear,
    gap_neighbours,
    geodesic_distance,
    resample_times,
    slerp_axis_angle,
)

F64 = torch.float64


def unit(v) -> torch.Tensor:
    return torch.nn.functional.normalize(torch.tensor(v, dtype=F64), dim=-1)


# ---------------------------------------------------------------- slerp


def test_slerp_endpoints_and_midpoint_about_one_axis():
    axis = unit([0.2, -0.4, 0.9])
    aa0, aa1 = 0.3 * axis, 1.9 * axis
    torch.testing.assert_close(slerp_axis_angle(aa0, aa1, torch.tensor(0.0, dtype=F64)), aa0, atol=1e-12, rtol=0)
    torch.testing.assert_close(slerp_axis_angle(aa0, aa1, torch.tensor(1.0, dtype=F64)), aa1, atol=1e-12, rtol=0)
    alphas = torch.tensor([0.25, 0.5, 0.8], dtype=F64)
    out = slerp_axis_angle(aa0.expand(3, 3), aa1.expand(3, 3), alphas)
    torch.testing.assert_close(out, (0.3 + 1.6 * alphas)[:, None] * axis, atol=1e-12, rtol=0)


def test_slerp_constant_angular_speed_between_general_rotations():
    g = torch.Generator().manual_seed(0)
    aa0, aa1 = torch.randn(2, 3, generator=g, dtype=F64)
    R0, R1 = axis_angle_to_rotmat(aa0), axis_angle_to_rotmat(aa1)
    total = geodesic_distance(R0, R1)
    for a in (0.1, 0.5, 0.9):
        Ra = axis_angle_to_rotmat(slerp_axis_angle(aa0, aa1, torch.tensor(a, dtype=F64)))
        torch.testing.assert_close(geodesic_distance(R0, Ra), a * total, atol=1e-10, rtol=0)
        torch.testing.assert_close(geodesic_distance(Ra, R1), (1 - a) * total, atol=1e-10, rtol=0)


def test_slerp_takes_the_shorter_arc():
    """From +170 deg to -170 deg about z the short way is through 180 deg, not through 0."""
    z = unit([0.0, 0.0, 1.0])
    mid = slerp_axis_angle(math.radians(170) * z, -math.radians(170) * z, torch.tensor(0.5, dtype=F64))
    R_mid = axis_angle_to_rotmat(mid)
    torch.testing.assert_close(R_mid, axis_angle_to_rotmat(math.pi * z), atol=1e-12, rtol=0)


def test_slerp_identical_and_zero_rotations_are_finite():
    aa = torch.tensor([[0.0, 0.0, 0.0], [0.4, 0.1, -0.2]], dtype=F64)
    out = slerp_axis_angle(aa, aa, torch.tensor([0.3, 0.7], dtype=F64))
    torch.testing.assert_close(out, aa, atol=1e-12, rtol=0)


@pytest.mark.parametrize("shape", [(), (5,), (2, 3)])
def test_slerp_batch_shapes(shape):
    g = torch.Generator().manual_seed(1)
    aa0, aa1 = torch.randn(2, *shape, 3, generator=g, dtype=F64)
    alpha = torch.rand(shape, generator=g, dtype=F64)
    assert slerp_axis_angle(aa0, aa1, alpha).shape == (*shape, 3)


def test_gradcheck_slerp():
    g = torch.Generator().manual_seed(2)
    aa0, aa1 = (torch.randn(2, 4, 3, generator=g, dtype=F64) * 0.8).unbind(0)
    alpha = torch.rand(4, generator=g, dtype=F64)
    assert torch.autograd.gradcheck(
        slerp_axis_angle, (aa0.requires_grad_(True), aa1.requires_grad_(True), alpha.requires_grad_(True))
    )


# ---------------------------------------------------------------- gap filling


def test_fill_gaps_axis_angle_reproduces_constant_speed_rotation():
    axis = unit([0.3, 0.5, -0.8])
    T = 12
    angles = 0.1 + 0.2 * torch.arange(T, dtype=F64)  # 0.1 .. 2.3 rad, 0.2 rad per frame
    truth = angles[:, None] * axis
    valid = torch.tensor([1, 0, 0, 1, 1, 0, 1, 0, 0, 0, 0, 1], dtype=torch.bool)
    garbage = torch.where(valid[:, None], truth, torch.full_like(truth, 7.0))
    out = fill_gaps_axis_angle(garbage, valid)
    torch.testing.assert_close(out, truth, atol=1e-12, rtol=0)
    assert torch.equal(out[valid], truth[valid])  # valid frames untouched, bit for bit


def test_fill_gaps_axis_angle_with_time_stamps():
    axis = unit([0.0, 1.0, 0.0])
    times = torch.tensor([0.0, 0.1, 0.35, 0.4, 1.0], dtype=F64)
    truth = (2.0 * times)[:, None] * axis  # 2 rad/s
    valid = torch.tensor([True, False, False, True, True])
    out = fill_gaps_axis_angle(torch.where(valid[:, None], truth, 0.0), valid, times=times)
    torch.testing.assert_close(out, truth, atol=1e-12, rtol=0)


def test_fill_gaps_axis_angle_ends_hold_nearest_valid_and_extra_dims():
    g = torch.Generator().manual_seed(3)
    rot = torch.randn(6, 15, 3, generator=g, dtype=F64)
    valid = torch.tensor([False, False, True, True, False, False])
    out = fill_gaps_axis_angle(rot, valid)
    assert out.shape == (6, 15, 3)
    for t in (0, 1):
        torch.testing.assert_close(axis_angle_to_rotmat(out[t]), axis_angle_to_rotmat(rot[2]), atol=1e-12, rtol=0)
    for t in (4, 5):
        torch.testing.assert_close(axis_angle_to_rotmat(out[t]), axis_angle_to_rotmat(rot[3]), atol=1e-12, rtol=0)


def test_fill_gaps_all_invalid_raises():
    with pytest.raises(ValueError, match="no valid frame"):
        fill_gaps_axis_angle(torch.zeros(4, 3), torch.zeros(4, dtype=torch.bool))
    with pytest.raises(ValueError, match="no valid frame"):
        fill_gaps_linear(torch.zeros(4, 2), torch.zeros(4, dtype=torch.bool))


def test_fill_gaps_shape_errors():
    with pytest.raises(ValueError, match="rotations"):
        fill_gaps_axis_angle(torch.zeros(5, 3), torch.ones(4, dtype=torch.bool))
    with pytest.raises(ValueError, match="values"):
        fill_gaps_linear(torch.zeros(5, 3), torch.ones(4, dtype=torch.bool))


def test_fill_gaps_linear_interpolates_and_holds():
    values = torch.tensor([[0.0, 0.0], [9.0, 9.0], [2.0, -4.0], [9.0, 9.0], [9.0, 9.0], [8.0, 2.0], [9.0, 9.0]], dtype=F64)
    valid = torch.tensor([False, False, True, False, False, True, False])
    out = fill_gaps_linear(values, valid)
    expected = torch.tensor([[2.0, -4.0], [2.0, -4.0], [2.0, -4.0], [4.0, -2.0], [6.0, 0.0], [8.0, 2.0], [8.0, 2.0]], dtype=F64)
    torch.testing.assert_close(out, expected, atol=1e-12, rtol=0)


def test_fill_gaps_linear_uses_time_stamps():
    times = torch.tensor([0.0, 0.9, 1.0], dtype=F64)
    values = torch.tensor([0.0, -1.0, 10.0], dtype=F64)
    out = fill_gaps_linear(values, torch.tensor([True, False, True]), times=times)
    torch.testing.assert_close(out, torch.tensor([0.0, 9.0, 10.0], dtype=F64), atol=1e-12, rtol=0)


def test_precomputed_gap_neighbours_give_the_same_fill():
    """``gap_neighbours`` computed once and passed in fills exactly as the times do."""
    g = torch.Generator().manual_seed(5)
    times = torch.tensor([0.0, 0.1, 0.35, 0.4, 1.0, 1.2], dtype=F64)
    valid = torch.tensor([False, True, False, False, True, False])
    prev, nxt, alpha = gap_neighbours(valid, times)
    assert prev.tolist() == [1, 1, 1, 1, 4, 4] and nxt.tolist() == [1, 1, 4, 4, 4, 4]
    torch.testing.assert_close(alpha[2], torch.tensor(0.25 / 0.9, dtype=F64))
    rot, vec = torch.randn(6, 15, 3, generator=g, dtype=F64), torch.randn(6, 4, generator=g, dtype=F64)
    assert torch.equal(fill_gaps_axis_angle(rot, valid, neighbours=(prev, nxt, alpha)), fill_gaps_axis_angle(rot, valid, times))
    assert torch.equal(fill_gaps_linear(vec, valid, neighbours=(prev, nxt, alpha)), fill_gaps_linear(vec, valid, times))


# ---------------------------------------------------------------- resampling


def test_resample_times_brackets_and_fractions():
    src = torch.tensor([0.0, 0.1, 0.2, 0.4], dtype=F64)
    dst = torch.tensor([-0.5, 0.0, 0.05, 0.1, 0.3, 0.4, 0.9], dtype=F64)
    i0, i1, alpha = resample_times(src, dst)
    values = torch.tensor([1.0, 2.0, 4.0, 8.0], dtype=F64)
    resampled = (1 - alpha) * values[i0] + alpha * values[i1]
    torch.testing.assert_close(resampled, torch.tensor([1.0, 1.0, 1.5, 2.0, 6.0, 8.0, 8.0], dtype=F64), atol=1e-12, rtol=0)
    assert bool((alpha >= 0).all() and (alpha <= 1).all())
    assert bool((i0 <= i1).all())


def test_resample_times_60_to_30_fps_picks_every_other_frame():
    src = torch.arange(60, dtype=F64) / 60.0
    dst = torch.arange(30, dtype=F64) / 30.0
    i0, i1, alpha = resample_times(src, dst)
    picked = torch.where(alpha > 0.5, i1, i0)
    assert torch.equal(picked, torch.arange(0, 60, 2))
    torch.testing.assert_close((1 - alpha) * src[i0] + alpha * src[i1], dst, atol=1e-12, rtol=0)


def test_resample_times_rejects_bad_source_shape():
    with pytest.raises(ValueError, match="src_times"):
        resample_times(torch.zeros(3, 2), torch.zeros(4))
