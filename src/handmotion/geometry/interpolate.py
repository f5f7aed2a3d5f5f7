"""Interpolation along time: SLERP of rotations, linear for vectors, gap filling.

Sequences are time-first: rotations (T, ..., 3) axis-angle, vectors (T, ..., D),
and a validity mask (T,). Gaps between valid frames are interpolated; frames
before the first and after the last valid frame hold the nearest valid value.
"""

from __future__ import annotations

import math

import roma
import torch

from handmotion.geometry.checks import check_shape
from handmotion.geometry.rotations import axis_angle_to_rotmat, rotmat_to_axis_angle


def slerp_rotmat(rotmat0: torch.Tensor, rotmat1: torch.Tensor, alpha: torch.Tensor) -> torch.Tensor:
    """Spherical interpolation between (..., 3, 3) rotation matrices at fractions
    ``alpha`` (...) in [0, 1], along the shorter arc: ``R0 exp(alpha log(R0^T R1))``.
    Differentiable everywhere but at a half-turn (roma's log and exp take Taylor
    branches near the identity), so the fitter resamples decoded poses with it."""
    delta = roma.rotmat_to_rotvec(rotmat0.transpose(-1, -2) @ rotmat1)
    return rotmat0 @ roma.rotvec_to_rotmat(alpha[..., None].to(delta.dtype) * delta)


def slerp_axis_angle(aa0: torch.Tensor, aa1: torch.Tensor, alpha: torch.Tensor) -> torch.Tensor:
    """``slerp_rotmat`` for (..., 3) axis-angles."""
    return rotmat_to_axis_angle(slerp_rotmat(axis_angle_to_rotmat(aa0), axis_angle_to_rotmat(aa1), alpha))


Neighbours = tuple[torch.Tensor, torch.Tensor, torch.Tensor]


def gap_neighbours(valid: torch.Tensor, times: torch.Tensor | None = None) -> Neighbours:
    """For (T,) bool ``valid`` and optional (T,) ``times`` (default: frame indices), per
    frame the index of the previous and of the next valid frame ((T,) long each; a valid
    frame is its own) and the fraction of the way between them ((T,) in [0, 1], by time).
    What the ``fill_gaps_*`` functions interpolate with; computed once, it can be passed
    to them for a mask that does not change."""
    check_shape(valid, ("T",), "valid")
    T = valid.shape[0]
    if not bool(valid.any()):
        raise ValueError("cannot interpolate: no valid frame in the sequence")
    idx = torch.arange(T, device=valid.device)
    t = idx.to(torch.float64) if times is None else times.to(torch.float64)
    big = torch.full_like(idx, T)
    prev = torch.where(valid, idx, torch.full_like(idx, -1)).cummax(0).values
    nxt = torch.where(valid, idx, big).flip(0).cummin(0).values.flip(0)
    first, last = int(idx[valid][0]), int(idx[valid][-1])
    prev = torch.where(prev < 0, torch.full_like(prev, first), prev)
    nxt = torch.where(nxt >= T, torch.full_like(nxt, last), nxt)
    span = t[nxt] - t[prev]
    alpha = torch.where(span > 0, (t - t[prev]) / torch.where(span > 0, span, torch.ones_like(span)), torch.zeros_like(span))
    return prev, nxt, alpha.clamp(0.0, 1.0)


def fill_gaps_axis_angle(rotations: torch.Tensor, valid: torch.Tensor, times: torch.Tensor | None = None,
                         neighbours: Neighbours | None = None) -> torch.Tensor:
    """SLERP over invalid frames of (T, ..., 3) axis-angle rotations; ``times`` (T,)
    optional time stamps (default: frame indices), or ``neighbours`` from
    ``gap_neighbours(valid, times)``. Valid frames are returned unchanged."""
    if rotations.dim() < 2 or rotations.shape[0] != valid.shape[0] or rotations.shape[-1] != 3:
        raise ValueError(f"rotations: expected shape ({valid.shape[0]}, ..., 3), got {tuple(rotations.shape)}")
    prev, nxt, alpha = gap_neighbours(valid, times) if neighbours is None else neighbours
    extra = rotations.dim() - 2
    a = alpha.to(rotations.dtype).reshape(-1, *([1] * extra)).expand(rotations.shape[:-1])
    out = slerp_axis_angle(rotations[prev], rotations[nxt], a)
    return torch.where(valid.reshape(-1, *([1] * (extra + 1))), rotations, out)


def fill_gaps_linear(values: torch.Tensor, valid: torch.Tensor, times: torch.Tensor | None = None,
                     neighbours: Neighbours | None = None) -> torch.Tensor:
    """Linear interpolation over invalid frames of (T, ...) values; holds at the ends.
    ``times`` or ``neighbours`` as for ``fill_gaps_axis_angle``."""
    if values.shape[0] != valid.shape[0]:
        raise ValueError(f"values: expected {valid.shape[0]} frames, got shape {tuple(values.shape)}")
    prev, nxt, alpha = gap_neighbours(valid, times) if neighbours is None else neighbours
    a = alpha.to(values.dtype).reshape(-1, *([1] * (values.dim() - 1)))
    out = (1.0 - a) * values[prev] + a * values[nxt]
    return torch.where(valid.reshape(-1, *([1] * (values.dim() - 1))), values, out)


def uniform_grid(duration_s: float, fps: float) -> torch.Tensor:
    """(N,) float64 time stamps ``0, 1/fps, ...`` covering ``[0, duration_s]``: the grid
    every resampling to a fixed rate uses (N = floor(duration_s * fps) + 1, with a
    1e-6 frame tolerance so a duration of whole frames keeps its last frame)."""
    if fps <= 0 or duration_s < 0:
        raise ValueError(f"uniform_grid needs fps > 0 and duration >= 0, got {fps} and {duration_s}")
    return torch.arange(int(math.floor(duration_s * fps + 1e-6)) + 1, dtype=torch.float64) / fps


def resample_times(src_times: torch.Tensor, dst_times: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """For each destination time (M,), the bracketing source indices i0, i1 (M,) and the
    fraction alpha (M,) between them; destination times outside the source range hold
    the end value. ``src_times`` (T,) must be increasing."""
    check_shape(src_times, ("T",), "src_times")
    i1 = torch.searchsorted(src_times.contiguous(), dst_times.contiguous(), right=False).clamp(0, len(src_times) - 1)
    i0 = (i1 - 1).clamp(min=0)
    t0, t1 = src_times[i0], src_times[i1]
    span = t1 - t0
    alpha = torch.where(span > 0, (dst_times - t0) / torch.where(span > 0, span, torch.ones_like(span)), torch.ones_like(span))
    return i0, i1, alpha.clamp(0.0, 1.0)
