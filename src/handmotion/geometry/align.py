"""Point-set alignment: similarity (Umeyama 1991) and rigid Procrustes, with masks.

All functions take ``source`` and ``target`` of shape (..., N, 3) and an optional
``mask`` (..., N) of points that count; the batch dims are independent problems
(one per frame in the metrics).
"""

from __future__ import annotations

import torch

from handmotion.geometry.checks import check_shape


def _weights(source: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    if mask is None:
        return torch.ones(source.shape[:-1], dtype=source.dtype, device=source.device)
    check_shape(mask, source.shape[:-1], "mask")
    return mask.to(source.dtype)


def umeyama(
    source: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None, with_scale: bool = True
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Least-squares ``target ~ s * R @ source + t``.

    Returns:
        scale (...), R (..., 3, 3) a proper rotation, t (..., 3). With
        ``with_scale=False`` the scale is 1 (rigid Procrustes). Problems whose
        weighted source points have no spread (none or one point) return scale 1,
        R identity and the translation between the centroids (zero with no points).
    """
    check_shape(source, ("...", "N", 3), "source")
    check_shape(target, source.shape, "target")
    w = _weights(source, mask)
    wsum = w.sum(-1, keepdim=True).clamp(min=1e-12)  # (..., 1)
    mu_s = (w[..., None] * source).sum(-2) / wsum
    mu_t = (w[..., None] * target).sum(-2) / wsum
    xs = source - mu_s[..., None, :]
    xt = target - mu_t[..., None, :]
    cov = (w[..., None, None] * xt[..., :, None] * xs[..., None, :]).sum(-3) / wsum[..., None]  # (..., 3, 3)
    U, S, Vh = torch.linalg.svd(cov)
    d = torch.sign(torch.linalg.det(U @ Vh))
    d = torch.where(d == 0, torch.ones_like(d), d)
    D = torch.diag_embed(torch.stack([torch.ones_like(d), torch.ones_like(d), d], dim=-1))
    var_s = (w * (xs**2).sum(-1)).sum(-1) / wsum[..., 0]
    degenerate = var_s == 0
    eye = torch.eye(3, dtype=source.dtype, device=source.device)
    R = torch.where(degenerate[..., None, None], eye, U @ D @ Vh)
    scale = torch.ones_like(var_s)
    if with_scale:
        fitted = (S * torch.diagonal(D, dim1=-2, dim2=-1)).sum(-1) / var_s.clamp(min=1e-12)
        scale = torch.where(degenerate, scale, fitted)
    t = mu_t - scale[..., None] * (R @ mu_s[..., None])[..., 0]
    return scale, R, t


def apply_similarity(points: torch.Tensor, scale: torch.Tensor, R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """(..., N, 3) -> ``scale * R @ p + t`` with the outputs of ``umeyama``."""
    return scale[..., None, None] * points @ R.transpose(-1, -2) + t[..., None, :]


def similarity_align(source: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """(..., N, 3): ``source`` moved onto ``target`` by the best similarity transform."""
    return apply_similarity(source, *umeyama(source, target, mask, with_scale=True))


def rigid_align(source: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """(..., N, 3): ``source`` moved onto ``target`` by the best rotation + translation."""
    return apply_similarity(source, *umeyama(source, target, mask, with_scale=False))
