"""Similarity (Umeyama) and rigid Procrustes alignment (handmotion.geometry.align)."""

from __future__ import annotations

import pytest
import torch

from handmotion.geometry import apply_similarity, axis_angle_to_rotmat, rigid_align, similarity_align, umeyama

F64 = torch.float64


def known_similarity(batch: tuple[int, ...] = (), seed: int = 0, n: int = 12):
    g = torch.Generator().manual_seed(seed)
    source = torch.randn(*batch, n, 3, generator=g, dtype=F64)
    R = axis_angle_to_rotmat(torch.randn(*batch, 3, generator=g, dtype=F64))
    scale = 0.5 + torch.rand(batch, generator=g, dtype=F64) * 2.0
    t = torch.randn(*batch, 3, generator=g, dtype=F64)
    return source, scale, R, t, apply_similarity(source, scale, R, t)


@pytest.mark.parametrize("batch", [(), (5,), (2, 3)])
def test_umeyama_recovers_known_similarity(batch):
    source, scale, R, t, target = known_similarity(batch)
    s_hat, R_hat, t_hat = umeyama(source, target)
    assert s_hat.shape == batch and R_hat.shape == (*batch, 3, 3) and t_hat.shape == (*batch, 3)
    torch.testing.assert_close(s_hat, scale, atol=1e-12, rtol=0)
    torch.testing.assert_close(R_hat, R, atol=1e-12, rtol=0)
    torch.testing.assert_close(t_hat, t, atol=1e-12, rtol=0)
    torch.testing.assert_close(similarity_align(source, target), target, atol=1e-12, rtol=0)


def test_apply_similarity_by_hand():
    p = torch.tensor([[1.0, 0.0, 0.0]], dtype=F64)
    R = axis_angle_to_rotmat(torch.tensor([0.0, 0.0, torch.pi / 2], dtype=F64))
    out = apply_similarity(p, torch.tensor(2.0, dtype=F64), R, torch.tensor([0.0, 0.0, 1.0], dtype=F64))
    torch.testing.assert_close(out, torch.tensor([[0.0, 2.0, 1.0]], dtype=F64), atol=1e-12, rtol=0)


def test_umeyama_with_mask_ignores_outliers():
    source, scale, R, t, target = known_similarity((4,), seed=1, n=15)
    mask = torch.ones(4, 15, dtype=torch.bool)
    mask[:, ::4] = False
    corrupted = torch.where(mask[..., None], target, target + 10.0 * torch.randn_like(target))
    s_hat, R_hat, t_hat = umeyama(source, corrupted, mask=mask)
    torch.testing.assert_close(s_hat, scale, atol=1e-12, rtol=0)
    torch.testing.assert_close(R_hat, R, atol=1e-12, rtol=0)
    torch.testing.assert_close(t_hat, t, atol=1e-12, rtol=0)
    # without the mask the outliers do pull the fit away
    s_bad, _, _ = umeyama(source, corrupted)
    assert (s_bad - scale).abs().max() > 1e-3


def test_umeyama_float_mask_same_as_bool_mask():
    source, _, _, _, target = known_similarity((), seed=2)
    target = target + 0.01 * torch.randn(target.shape, generator=torch.Generator().manual_seed(3), dtype=F64)
    mask = torch.tensor([True] * 8 + [False] * 4)
    for a, b in zip(umeyama(source, target, mask), umeyama(source, target, mask.to(F64))):
        torch.testing.assert_close(a, b)


def test_umeyama_is_least_squares_on_noisy_data():
    """The optimum is stationary: perturbing s, R or t never lowers the squared error."""
    source, _, _, _, target = known_similarity((), seed=4)
    target = target + 0.05 * torch.randn(target.shape, generator=torch.Generator().manual_seed(5), dtype=F64)
    s, R, t = umeyama(source, target)
    best = ((apply_similarity(source, s, R, t) - target) ** 2).sum()
    dR = axis_angle_to_rotmat(torch.tensor([1e-3, -2e-3, 1e-3], dtype=F64))
    for cand in [(s * 1.001, R, t), (s, dR @ R, t), (s, R, t + 1e-3)]:
        assert ((apply_similarity(source, *cand) - target) ** 2).sum() > best


def test_rigid_align_keeps_scale_one():
    source, _, R, t, target = known_similarity((3,), seed=6)
    s, R_hat, t_hat = umeyama(source, target, with_scale=False)
    torch.testing.assert_close(s, torch.ones(3, dtype=F64), atol=0, rtol=0)
    # rigid on a pure rigid motion is exact
    rigid_target = apply_similarity(source, torch.ones(3, dtype=F64), R, t)
    torch.testing.assert_close(rigid_align(source, rigid_target), rigid_target, atol=1e-12, rtol=0)
    # the rigidly aligned copy keeps the source's size (pairwise distances)
    aligned = rigid_align(source, target)
    torch.testing.assert_close(torch.cdist(aligned, aligned), torch.cdist(source, source), atol=1e-12, rtol=0)


def test_reflection_gives_proper_rotation():
    """A mirrored target has no exact rotation; the result must still have det +1."""
    g = torch.Generator().manual_seed(7)
    source = torch.randn(10, 3, generator=g, dtype=F64)
    mirrored = source * torch.tensor([-1.0, 1.0, 1.0], dtype=F64)
    for with_scale in (True, False):
        s, R, _ = umeyama(source, mirrored, with_scale=with_scale)
        assert torch.linalg.det(R).item() == pytest.approx(1.0, abs=1e-12)
        torch.testing.assert_close(R.T @ R, torch.eye(3, dtype=F64), atol=1e-12, rtol=0)
        assert s.item() > 0


def test_planar_points_are_recovered():
    """Coplanar points (rank-2 covariance) still give the exact rotation."""
    g = torch.Generator().manual_seed(8)
    source = torch.randn(9, 3, generator=g, dtype=F64)
    source[:, 2] = 0.0
    R = axis_angle_to_rotmat(torch.tensor([0.4, -1.1, 0.3], dtype=F64))
    target = apply_similarity(source, torch.tensor(1.7, dtype=F64), R, torch.tensor([0.1, 0.2, 0.3], dtype=F64))
    s_hat, R_hat, _ = umeyama(source, target)
    torch.testing.assert_close(R_hat, R, atol=1e-10, rtol=0)
    assert s_hat.item() == pytest.approx(1.7, abs=1e-12)


def test_no_valid_point_returns_identity():
    source, _, _, _, target = known_similarity((2,), seed=9)
    s, R, t = umeyama(source, target, mask=torch.zeros(2, 12, dtype=torch.bool))
    torch.testing.assert_close(s, torch.ones(2, dtype=F64), atol=0, rtol=0)
    torch.testing.assert_close(R, torch.eye(3, dtype=F64).expand(2, 3, 3), atol=0, rtol=0)
    torch.testing.assert_close(t, torch.zeros(2, 3, dtype=F64), atol=0, rtol=0)


def test_single_valid_point_gives_pure_translation():
    source, _, _, _, target = known_similarity((), seed=10)
    mask = torch.zeros(12, dtype=torch.bool)
    mask[3] = True
    s, R, t = umeyama(source, target, mask=mask)
    assert s.item() == 1.0
    torch.testing.assert_close(R, torch.eye(3, dtype=F64), atol=0, rtol=0)
    torch.testing.assert_close(apply_similarity(source, s, R, t)[3], target[3], atol=1e-12, rtol=0)


def test_gradcheck_similarity_align():
    source, _, _, _, target = known_similarity((), seed=11, n=6)
    target = target + 0.1 * torch.randn(target.shape, generator=torch.Generator().manual_seed(12), dtype=F64)
    assert torch.autograd.gradcheck(similarity_align, (source.requires_grad_(True), target.requires_grad_(True)))


def test_shape_errors():
    with pytest.raises(ValueError, match="target"):
        umeyama(torch.zeros(5, 3), torch.zeros(4, 3))
    with pytest.raises(ValueError, match="source"):
        umeyama(torch.zeros(5, 2), torch.zeros(5, 2))
    with pytest.raises(ValueError, match="mask"):
        umeyama(torch.zeros(5, 3), torch.zeros(5, 3), mask=torch.ones(4, dtype=torch.bool))
