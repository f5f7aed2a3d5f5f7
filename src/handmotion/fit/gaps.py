"""The hand's root (global orientation and translation) over frames without evidence,
solved exactly.

On a frame with no confident keypoint and no initial estimate, the only terms of the
objective that involve the root are its smoothness terms (fit/losses.py): the
translation's velocity and acceleration, quadratic in the translation, and the
orientation's geodesic velocity. Their minimiser over such frames, given the frames with
evidence, has a closed form: for the translation a sparse linear solve, for the
orientation SLERP between the nearest frames with evidence (held past the first and last)
at steps in proportion to the squared time steps (the term is a mean of squared per-step
velocities; on evenly spaced frames this is SLERP in time). Adam leaves the slow, low-frequency part of a long
gap far from that minimiser in a few hundred iterations (over a 1 s cover of a still
hand the wrist's depth fell 10 cm and came back: benchmarks/gap_root.py), so the fitter
replaces the gap frames by it after each stage (``FitConfig.solve_gap_root``).
"""

from __future__ import annotations

import warnings

import numpy as np
import scipy.sparse
import scipy.sparse.linalg
import torch

from handmotion.geometry.interpolate import fill_gaps_axis_angle


def smoothness_matrix(rate: np.ndarray, velocity_weight: float, acceleration_weight: float) -> scipy.sparse.csr_matrix:
    """(T, T) Q with ``velocity_weight * translation_smoothness_loss(x) +
    acceleration_weight * translation_acceleration_loss(x) = x^T Q x / 2`` summed over the
    columns of a (T, D) path x; ``rate`` (T-1,) 1/s between consecutive frames."""
    T = len(rate) + 1
    q = scipy.sparse.csr_matrix((T, T))
    if T < 2:
        return q
    diff = scipy.sparse.diags([-np.ones(T - 1), np.ones(T - 1)], [0, 1], shape=(T - 1, T))
    vel = scipy.sparse.diags(rate) @ diff  # (T-1, T): velocities (1/s)
    q = q + (velocity_weight / (T - 1)) * (vel.T @ vel)
    if T >= 3 and acceleration_weight:
        dt = 1.0 / rate
        half = 0.5 * (dt[1:] + dt[:-1])
        diff2 = scipy.sparse.diags([-np.ones(T - 2), np.ones(T - 2)], [0, 1], shape=(T - 2, T - 1))
        acc = scipy.sparse.diags(1.0 / half) @ diff2 @ vel  # (T-2, T): accelerations (1/s^2)
        q = q + (acceleration_weight / (T - 2)) * (acc.T @ acc)
    return q.tocsr()


def solve_path(path: torch.Tensor, free: torch.Tensor, rate: torch.Tensor, velocity_weight: float,
               acceleration_weight: float) -> torch.Tensor:
    """(T, D) ``path`` with its ``free`` (T,) frames replaced by the minimiser of its
    smoothness terms (``smoothness_matrix``) given the other frames. Unchanged where no
    frame or every frame is free, or where the minimiser is not unique."""
    if not bool(free.any()) or bool(free.all()) or path.shape[0] < 2 or not (velocity_weight or acceleration_weight):
        return path
    q = smoothness_matrix(rate.detach().cpu().double().numpy(), velocity_weight, acceleration_weight)
    f = free.cpu().numpy()
    g, o = np.flatnonzero(f), np.flatnonzero(~f)
    x = path.detach().cpu().double().numpy()
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("error", scipy.sparse.linalg.MatrixRankWarning)
        try:
            solved = scipy.sparse.linalg.spsolve(q[g][:, g].tocsc(), -(q[g][:, o] @ x[o]))
        except scipy.sparse.linalg.MatrixRankWarning:
            return path
    solved = np.asarray(solved).reshape(len(g), -1)
    if not np.isfinite(solved).all():
        return path
    out = path.detach().clone()
    out[torch.as_tensor(g, device=path.device)] = torch.as_tensor(solved, dtype=path.dtype, device=path.device)
    return out


def solve_orientation(orient_aa: torch.Tensor, free: torch.Tensor, rate: torch.Tensor) -> torch.Tensor:
    """(T, 3) axis-angle orientations with the ``free`` frames replaced by the minimiser of
    ``rotation_smoothness_loss`` given the others: SLERP between the nearest other frames,
    at fractions of the summed squared time steps (``rate`` (T-1,) 1/s), held past the ends."""
    if not bool(free.any()) or bool(free.all()):
        return orient_aa
    dt2 = (1.0 / rate.to(torch.float64)) ** 2
    pseudo_time = torch.cat([dt2.new_zeros(1), torch.cumsum(dt2, 0)]).to(orient_aa.device)
    return fill_gaps_axis_angle(orient_aa, ~free, pseudo_time)
