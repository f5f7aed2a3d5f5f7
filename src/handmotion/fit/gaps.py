"""The hand's root (global orientation and translation) over frames without evidence,
solved exactly.

On a frame with no confident keypoint and no initial estimate, the only terms of the
objective that involve the root are its smoothness terms (fit/losses.py): the
translation's velocity and acceleration, quadratic in the translation, and the
orientation's geodesic velocity and acceleration. Their minimiser over such frames, given
the frames with evidence, has a closed form: for the translation a linear solve per run of
such frames, for the orientation's velocity term alone SLERP between the nearest frames
with evidence (held past the first and last) at steps in proportion to the squared time
steps (the term is a mean of squared per-step velocities; on evenly spaced frames this is
SLERP in time). With an acceleration weight for the orientation (``solve_rotations``) the
same linear solve as the translation's runs on its rotation vectors about the frame before
the gap, exact about a fixed axis and a linearisation otherwise. Adam leaves
the slow, low-frequency part of a long gap far from that minimiser in a few hundred
iterations (over a 1 s cover of a still hand the wrist's depth fell 10 cm and came back:
benchmarks/gap_root.py), so the fitter replaces the gap frames by it after each stage
(``FitConfig.solve_gap_root``). Everything stays in torch, on the variables' device.
"""

from __future__ import annotations

import torch

from handmotion.geometry.interpolate import fill_gaps_axis_angle
from handmotion.geometry.rotations import axis_angle_to_rotmat, rotmat_to_axis_angle

#: Frames either side that a frame's smoothness terms reach (the acceleration term spans three).
_REACH = 2


def smoothness_matrix(rate: torch.Tensor, velocity_weight: float, acceleration_weight: float,
                      num_frames: int | None = None) -> torch.Tensor:
    """(S, S) float64 Q of the velocity and acceleration terms that lie inside S consecutive
    frames (``rate`` (S-1,) 1/s between them), each term's mean taken over a track of
    ``num_frames`` frames (default S): over a whole track, ``velocity_weight *
    translation_smoothness_loss(x) + acceleration_weight * translation_acceleration_loss(x)
    = x^T Q x / 2`` summed over the columns of a (S, D) path x."""
    rate = rate.to(torch.float64)
    S = rate.shape[0] + 1
    T = S if num_frames is None else num_frames
    q = rate.new_zeros(S, S)
    if S < 2:
        return q
    diff = torch.diff(torch.eye(S, dtype=rate.dtype, device=rate.device), dim=0)  # (S-1, S)
    vel = rate[:, None] * diff  # (S-1, S): velocities (1/s)
    q = q + (velocity_weight / (T - 1)) * (vel.T @ vel)
    if S >= 3 and acceleration_weight:
        dt = 1.0 / rate
        half = 0.5 * (dt[1:] + dt[:-1])
        acc = torch.diff(vel, dim=0) / half[:, None]  # (S-2, S): accelerations (1/s^2)
        q = q + (acceleration_weight / (T - 2)) * (acc.T @ acc)
    return q


def _blocks(free: torch.Tensor) -> list[tuple[int, int]]:
    """(first, last) of the runs of ``free`` (T,) frames, runs closer than ``_REACH`` + 1
    frames merged (their terms share frames, so they are solved together)."""
    idx = torch.nonzero(free).flatten().tolist()
    out: list[list[int]] = []
    for f in idx:
        if out and f - out[-1][1] <= _REACH:
            out[-1][1] = f
        else:
            out.append([f, f])
    return [(a, b) for a, b in out]


def solve_path(path: torch.Tensor, free: torch.Tensor, rate: torch.Tensor, velocity_weight: float,
               acceleration_weight: float) -> torch.Tensor:
    """(T, D) ``path`` with its ``free`` (T,) frames replaced by the minimiser of its
    smoothness terms (``smoothness_matrix``, ``rate`` (T-1,) 1/s) given the other frames;
    each block of free frames is solved on the window its terms reach. Unchanged where no
    frame or every frame is free, and a block unchanged where its minimiser is not unique."""
    T = path.shape[0]
    if not bool(free.any()) or bool(free.all()) or T < 2 or not (velocity_weight or acceleration_weight):
        return path
    out = path.detach().clone()
    x = out.to(torch.float64)
    for a, b in _blocks(free):
        lo, hi = _window(a, b, T)
        g = free[lo:hi + 1]
        solved = _solve_window(x[lo:hi + 1], g, rate[lo:hi], velocity_weight, acceleration_weight, T)
        if solved is not None:
            out[lo:hi + 1][g] = solved.to(path.dtype)
    return out


def _window(first: int, last: int, num_frames: int) -> tuple[int, int]:
    """(lo, hi): the frames a block ``first..last``'s smoothness terms reach."""
    return max(first - _REACH, 0), min(last + _REACH, num_frames - 1)


def _solve_window(x: torch.Tensor, free: torch.Tensor, rate: torch.Tensor, velocity_weight: float,
                  acceleration_weight: float, num_frames: int) -> torch.Tensor | None:
    """(F, D) float64 minimiser over the ``free`` (S,) rows of a window's (S, D) float64 path
    ``x`` (``rate`` (S-1,) 1/s, terms' means over ``num_frames``); None where it is not unique."""
    q = smoothness_matrix(rate, velocity_weight, acceleration_weight, num_frames)
    solved, info = torch.linalg.solve_ex(q[free][:, free], -(q[free][:, ~free] @ x[~free]))
    return solved if int(info) == 0 and bool(torch.isfinite(solved).all()) else None


def solve_orientation(orient_aa: torch.Tensor, free: torch.Tensor, rate: torch.Tensor) -> torch.Tensor:
    """(T, 3) axis-angle orientations with the ``free`` frames replaced by the minimiser of
    ``rotation_smoothness_loss`` given the others: SLERP between the nearest other frames,
    at fractions of the summed squared time steps (``rate`` (T-1,) 1/s), held past the ends."""
    if not bool(free.any()) or bool(free.all()):
        return orient_aa
    dt2 = (1.0 / rate.to(torch.float64)) ** 2
    pseudo_time = torch.cat([dt2.new_zeros(1), torch.cumsum(dt2, 0)]).to(orient_aa.device)
    return fill_gaps_axis_angle(orient_aa, ~free, pseudo_time)


def solve_rotations(aa: torch.Tensor, free: torch.Tensor, rate: torch.Tensor, velocity_weight: float,
                    acceleration_weight: float) -> torch.Tensor:
    """(T, ..., 3) axis-angle rotations with the ``free`` (T,) frames replaced by the
    minimiser of a velocity and an acceleration term (``smoothness_matrix``, ``rate``
    (T-1,) 1/s) of their rotation vectors about each block's anchor (the frame before
    it, or after it at a track's start). An acceleration term carries the rotation's
    angular velocity from the frames either side into a gap, where the velocity term alone
    turns at constant speed: without one, this is ``solve_orientation`` (SLERP). About the
    anchor, SLERP is a straight line, so the two agree where the acceleration weight is 0;
    the frames past the gap's far end, two at most, are linearised about the anchor. The
    rotations are converted for all blocks at once; only the small linear solves loop."""
    if not acceleration_weight:
        return solve_orientation(aa, free, rate)
    T = aa.shape[0]
    if not bool(free.any()) or bool(free.all()) or T < 3:
        return aa
    rotmats = axis_angle_to_rotmat(aa.detach().to(torch.float64))  # (T, ..., 3, 3)
    blocks = _blocks(free)
    windows = [_window(a, b, T) for a, b in blocks]
    frames = torch.cat([torch.arange(lo, hi + 1) for lo, hi in windows]).to(aa.device)
    anchor_of = [a - 1 if a > 0 else b + 1 for a, b in blocks]
    anchors = torch.cat([torch.full((hi - lo + 1,), k) for k, (lo, hi) in zip(anchor_of, windows)]).to(aa.device)
    local = rotmat_to_axis_angle(rotmats[anchors].transpose(-1, -2) @ rotmats[frames])  # (N, ..., 3)
    rate64 = rate.to(torch.float64)
    solved_frames, solved_anchors, solved = [], [], []
    start = 0
    for anchor, (lo, hi) in zip(anchor_of, windows):
        size = hi - lo + 1
        g = free[lo:hi + 1]
        x = _solve_window(local[start:start + size].reshape(size, -1), g, rate64[lo:hi], velocity_weight,
                          acceleration_weight, T)
        start += size
        if x is not None:
            solved_frames.append(lo + torch.nonzero(g).flatten())
            solved_anchors.append(torch.full((x.shape[0],), anchor))
            solved.append(x)
    out = aa.detach().clone()
    if solved:
        idx = torch.cat(solved_frames).to(aa.device)
        rot = rotmats[torch.cat(solved_anchors).to(aa.device)] @ axis_angle_to_rotmat(
            torch.cat(solved).reshape(-1, *aa.shape[1:]))
        out[idx] = rotmat_to_axis_angle(rot).to(aa.dtype)
    return out
