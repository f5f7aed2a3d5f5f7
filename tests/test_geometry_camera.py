"""Pinhole projection, back-projection and intrinsics (handmotion.geometry.camera)."""

from __future__ import annotations

import math

import pytest
import torch

from handmotion.geometry import DEFAULT_HFOV_DEG, backproject_depth, check_intrinsics, default_intrinsics, project_points
from handmotion.geometry.camera import MIN_DEPTH_M

F64 = torch.float64


def make_K(fx=800.0, fy=820.0, cx=320.0, cy=240.0, s=0.0) -> torch.Tensor:
    return torch.tensor([[fx, s, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dtype=F64)


def test_projection_of_known_point():
    # X = (0.1, -0.05, 0.5) m: u = 800 * 0.2 + 320 = 480, v = 820 * -0.1 + 240 = 158
    uv = project_points(torch.tensor([[0.1, -0.05, 0.5]], dtype=F64), make_K())
    torch.testing.assert_close(uv, torch.tensor([[480.0, 158.0]], dtype=F64), atol=1e-12, rtol=0)


def test_projection_with_skew():
    uv = project_points(torch.tensor([[0.1, -0.05, 0.5]], dtype=F64), make_K(s=10.0))
    # u gains s * y / z = 10 * -0.1 = -1
    torch.testing.assert_close(uv, torch.tensor([[479.0, 158.0]], dtype=F64), atol=1e-12, rtol=0)


def test_projection_agrees_with_homogeneous_matrix_product():
    g = torch.Generator().manual_seed(0)
    pts = torch.randn(4, 6, 3, generator=g, dtype=F64) * 0.1 + torch.tensor([0.0, 0.0, 0.6], dtype=F64)
    K = make_K(s=3.0)
    hom = pts @ K.T
    torch.testing.assert_close(project_points(pts, K), hom[..., :2] / hom[..., 2:], atol=1e-10, rtol=0)


def test_principal_axis_projects_to_principal_point_and_y_down():
    K = make_K()
    uv = project_points(torch.tensor([[0.0, 0.0, 2.0], [0.0, 0.1, 2.0], [0.1, 0.0, 2.0]], dtype=F64), K)
    torch.testing.assert_close(uv[0], torch.tensor([320.0, 240.0], dtype=F64))
    assert uv[1, 1] > 240.0  # +y (down) goes down the image
    assert uv[2, 0] > 320.0  # +x (right) goes right


def test_batched_intrinsics_broadcast_per_batch():
    pts = torch.tensor([[[0.1, 0.1, 1.0]], [[0.1, 0.1, 1.0]]], dtype=F64)  # (2, 1, 3)
    K = torch.stack([make_K(fx=100.0, fy=100.0), make_K(fx=200.0, fy=200.0)])  # (2, 3, 3)
    uv = project_points(pts, K)
    assert uv.shape == (2, 1, 2)
    torch.testing.assert_close(uv[:, 0, 0], torch.tensor([330.0, 340.0], dtype=F64))


@pytest.mark.parametrize("shape", [(), (5,), (2, 3)])
def test_backproject_inverts_projection(shape):
    g = torch.Generator().manual_seed(1)
    pts = torch.randn(*shape, 7, 3, generator=g, dtype=F64) * 0.2
    pts[..., 2] = pts[..., 2].abs() + 0.3
    K = make_K()
    uv = project_points(pts, K)
    assert uv.shape == (*shape, 7, 2)
    torch.testing.assert_close(backproject_depth(uv, pts[..., 2], K), pts, atol=1e-12, rtol=0)


def test_points_behind_camera_project_to_finite_pixels():
    uv = project_points(torch.tensor([[0.1, 0.1, 0.0], [0.1, 0.1, -1.0]], dtype=F64), make_K())
    assert torch.isfinite(uv).all()
    # clamped to the minimum depth
    torch.testing.assert_close(uv[0], torch.tensor([320.0 + 800.0 * 0.1 / MIN_DEPTH_M, 240.0 + 820.0 * 0.1 / MIN_DEPTH_M], dtype=F64))


def test_gradcheck_projection():
    g = torch.Generator().manual_seed(2)
    pts = (torch.randn(5, 3, generator=g, dtype=F64) * 0.1 + torch.tensor([0.0, 0.0, 0.5], dtype=F64)).requires_grad_(True)
    K = make_K(s=2.0).requires_grad_(True)
    assert torch.autograd.gradcheck(project_points, (pts, K))


def test_default_intrinsics_field_of_view():
    K = default_intrinsics(640, 480)
    f = 320.0 / math.tan(math.radians(DEFAULT_HFOV_DEG / 2))
    torch.testing.assert_close(K, make_K(fx=f, fy=f, cx=320.0, cy=240.0), atol=1e-12, rtol=0)
    check_intrinsics(K)
    # a ray at half the horizontal FOV lands on the image's left / right border
    half = math.radians(DEFAULT_HFOV_DEG / 2)
    rays = torch.tensor([[math.tan(half), 0.0, 1.0], [-math.tan(half), 0.0, 1.0]], dtype=F64)
    torch.testing.assert_close(project_points(rays, K)[:, 0], torch.tensor([640.0, 0.0], dtype=F64), atol=1e-9, rtol=0)


def test_default_intrinsics_other_fov_and_dtype():
    K = default_intrinsics(1000, 500, hfov_deg=90.0, dtype=torch.float32)
    assert K.dtype == torch.float32
    assert K[0, 0].item() == pytest.approx(500.0)  # tan(45 deg) = 1
    assert K[1, 2].item() == pytest.approx(250.0)


@pytest.mark.parametrize("args", [(0, 480), (640, -1), (640, 480, 0.0), (640, 480, 180.0)])
def test_default_intrinsics_rejects_bad_input(args):
    with pytest.raises(ValueError):
        default_intrinsics(*args)


def test_check_intrinsics_accepts_batches():
    check_intrinsics(torch.stack([make_K(), make_K(s=1.0)]))


@pytest.mark.parametrize(
    ("K", "why"),
    [
        (make_K(fx=-800.0), "negative fx"),
        (make_K(fy=0.0), "zero fy"),
        (torch.tensor([[800.0, 0, 320], [0, 800, 240], [0, 0, 2.0]], dtype=F64), "last row (0, 0, 2)"),
        (torch.tensor([[800.0, 0, 320], [0, 800, 240], [0.1, 0, 1]], dtype=F64), "last row (0.1, 0, 1)"),
        (torch.tensor([[800.0, 0, 320], [5.0, 800, 240], [0, 0, 1]], dtype=F64), "below-diagonal entry"),
    ],
)
def test_check_intrinsics_rejects_non_pinhole(K, why):
    with pytest.raises(ValueError, match="not a pinhole camera matrix"):
        check_intrinsics(K)


def test_check_intrinsics_rejects_nan_and_inf_and_wrong_shape():
    K = make_K()
    K[0, 2] = float("nan")
    with pytest.raises(ValueError, match="NaN or inf"):
        check_intrinsics(K, name="K_cam")
    K = make_K()
    K[1, 1] = float("inf")
    with pytest.raises(ValueError, match="NaN or inf"):
        check_intrinsics(K)
    with pytest.raises(ValueError, match=r"K: expected shape \(\.\.\., 3, 3\), got \(3, 4\)"):
        check_intrinsics(torch.zeros(3, 4))


def test_project_points_shape_errors():
    with pytest.raises(ValueError, match="points_cam"):
        project_points(torch.zeros(4, 2), make_K())
    with pytest.raises(ValueError, match="K"):
        project_points(torch.zeros(4, 3), torch.zeros(3, 4))
