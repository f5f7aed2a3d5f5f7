"""Loss terms of the fitting objective (paper, section "Latent Optimization").

Pure functions of tensors. Time is the first axis of per-frame inputs; masks are
bool (T,) or (T, J) with True = evidence present. Every term is a mean over the
frames (or frame pairs) it covers, so that a masked frame contributes nothing and
the weights of fit/config.py keep their meaning for any sequence length.
"""

from __future__ import annotations

import torch

from handmotion.geometry.camera import project_points
from handmotion.geometry.rotations import geodesic_distance, sine_axis


def _masked_mean(values: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """Mean of (T, ...) ``values`` over frames where ``mask`` (T,) is True (0 if none)."""
    if mask is None:
        return values.mean() if values.numel() else values.sum()
    m = mask.to(values.dtype).reshape(mask.shape + (1,) * (values.dim() - mask.dim()))
    denom = (m.expand_as(values).sum()).clamp(min=1.0)
    return (values * m).sum() / denom


def geman_mcclure(sq_residual: torch.Tensor, sigma: float) -> torch.Tensor:
    """Geman-McClure robust cost of a squared residual r^2 (Geman & McClure 1987):
    ``sigma^2 r^2 / (sigma^2 + r^2)``, same units as r^2, saturating at sigma^2."""
    s2 = sigma * sigma
    return s2 * sq_residual / (s2 + sq_residual)


def keypoint_reprojection_loss(
    joints_cam: torch.Tensor, keypoints2d_px: torch.Tensor, confidence: torch.Tensor, K: torch.Tensor, sigma_px: float
) -> torch.Tensor:
    """L_2D: sum over the 21 joints of ``confidence^2 * GM(|Pi(J) - x|)`` averaged over frames.

    Args:
        joints_cam: (T, 21, 3) joints in the camera frame, metres.
        keypoints2d_px: (T, 21, 2) detected keypoints, pixels.
        confidence: (T, 21) in [0, 1]; 0 means no evidence (no gradient flows from it).
        K: (3, 3) intrinsics.
        sigma_px: Geman-McClure scale in pixels.

    The confidence is squared as in the authors' code (weights in fit/config.py assume it).
    """
    proj = project_points(joints_cam, K)
    sq = ((proj - keypoints2d_px) ** 2).sum(-1)
    w = confidence**2
    per_frame = (w * geman_mcclure(sq, sigma_px)).sum(-1)
    frames = confidence.amax(-1) > 0
    return _masked_mean(per_frame, frames)


def orientation_data_loss(rotmat: torch.Tensor, rotmat_init: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """L_o: mean squared geodesic distance (rad^2) between (T, 3, 3) orientations and
    their initial values, over frames where ``mask`` (T,) holds an initial estimate."""
    return _masked_mean(geodesic_distance(rotmat, rotmat_init) ** 2, mask)


def translation_data_loss(transl: torch.Tensor, transl_init: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """L_tr: mean squared distance (m^2) of (T, 3) translations to their initial values."""
    return _masked_mean(((transl - transl_init) ** 2).sum(-1), mask)


def shape_prior_loss(betas: torch.Tensor) -> torch.Tensor:
    """L_beta: |betas|^2 for (..., 10) shape coefficients (summed over leading dims)."""
    return (betas**2).sum()


def pose_residual_loss(residual: torch.Tensor) -> torch.Tensor:
    """Size of a (T, 15, 3) axis-angle pose residual: ``sum_j |r_j|^2`` averaged over frames (rad^2).
    Its velocity term is ``translation_smoothness_loss`` of the (T, 45) residual."""
    return (residual**2).sum((-1, -2)).mean()


def _per_step(rate: float | torch.Tensor, like: torch.Tensor) -> float | torch.Tensor:
    """``rate`` (1/s): a number, or (T-1,) per consecutive pair shaped to broadcast over ``like``."""
    if isinstance(rate, torch.Tensor):
        return rate.to(like).reshape((-1,) + (1,) * (like.dim() - 1))
    return rate


def _change_per_time(vel: torch.Tensor, rate: float | torch.Tensor) -> torch.Tensor:
    """(T-2, ...) change of the (T-1, ...) per-step velocities ``vel`` over the mean of
    the two steps' durations; ``rate`` as ``_per_step`` returns it."""
    if isinstance(rate, torch.Tensor):
        dt = 1.0 / rate
        return (vel[1:] - vel[:-1]) / (0.5 * (dt[1:] + dt[:-1]))
    return (vel[1:] - vel[:-1]) * rate


def rotation_smoothness_loss(rotmat: torch.Tensor, rate: float | torch.Tensor) -> torch.Tensor:
    """L_os: mean over consecutive frames of ``(rate * geodesic(R_t+1, R_t))^2 / 2`` for
    (T, ..., 3, 3) rotations (rad^2/s^2; the extra dims are averaged too). ``rate``: the
    frame rate (1/s), or (T-1,) 1 / the time step of each consecutive pair."""
    if rotmat.shape[0] < 2:
        return rotmat.sum() * 0.0
    d = geodesic_distance(rotmat[1:], rotmat[:-1])
    d = d * _per_step(rate, d)
    return 0.5 * (d**2).mean()


#: Taylor coefficients of asin(x) / x in x^2 (``rotation_acceleration_loss``).
_ASIN_OVER_X = (1.0, 1.0 / 6.0, 3.0 / 40.0, 5.0 / 112.0, 35.0 / 1152.0)


def rotation_acceleration_loss(rotmat: torch.Tensor, rate: float | torch.Tensor) -> torch.Tensor:
    """Mean over the interior frames of ``|alpha_t|^2 / 2`` for (T, ..., 3, 3) rotations
    (rad^2/s^4; the extra dims, such as a local pose's joints, are averaged too):
    ``alpha_t`` the change of the body-frame angular velocity over the local time steps
    (rad/s^2), a step's velocity being the rotation vector of ``R_t^T R_t+1``
    over its time step (from the skew part ``sin(theta) * axis`` times a series of
    asin(x) / x in x^2, smooth everywhere and exact to 1e-5 below 0.5 rad per step);
    ``rate`` as in ``rotation_smoothness_loss``. Zero for rotation at constant angular
    velocity, so it removes frame-to-frame jitter without holding back a turning hand."""
    if rotmat.shape[0] < 3:
        return rotmat.sum() * 0.0
    sin_axis = sine_axis(rotmat[:-1].transpose(-1, -2) @ rotmat[1:])  # (T-1, ..., 3) of R_t^T R_t+1
    x2 = (sin_axis**2).sum(-1, keepdim=True)
    angle_over_sine = sum(c * x2**n for n, c in enumerate(_ASIN_OVER_X))
    r = _per_step(rate, sin_axis)
    vel = sin_axis * angle_over_sine * r
    return 0.5 * (_change_per_time(vel, r) ** 2).sum(-1).mean()


def translation_smoothness_loss(transl: torch.Tensor, rate: float | torch.Tensor) -> torch.Tensor:
    """L_ts: mean over consecutive frames of ``|rate * (tau_t+1 - tau_t)|^2 / 2`` (m^2/s^2);
    ``rate`` as in ``rotation_smoothness_loss``."""
    if transl.shape[0] < 2:
        return transl.sum() * 0.0
    step = transl[1:] - transl[:-1]
    return 0.5 * ((step * _per_step(rate, step)) ** 2).sum(-1).mean()


def translation_acceleration_loss(transl: torch.Tensor, rate: float | torch.Tensor) -> torch.Tensor:
    """Mean over the interior frames of ``|a_t|^2 / 2`` for (T, 3) translations (m^2/s^4),
    ``a_t`` the second difference over the local time steps (m/s^2); ``rate`` as in
    ``rotation_smoothness_loss``. Zero for motion at constant velocity, so it removes
    frame-to-frame jitter without holding back a hand that moves fast."""
    if transl.shape[0] < 3:
        return transl.sum() * 0.0
    step = transl[1:] - transl[:-1]
    r = _per_step(rate, step)
    vel = step * r
    return 0.5 * (_change_per_time(vel, r) ** 2).sum(-1).mean()


def landmark3d_loss(
    joints_cam: torch.Tensor, landmarks3d: torch.Tensor, confidence: torch.Tensor, sigma_m: float
) -> torch.Tensor:
    """L_3D: centroid-relative 3D landmark term, ``sum_j confidence^2 * GM(|d_j|)`` averaged
    over frames with evidence, where ``d_j = (J_j - c_J) - (L_j - c_L)`` and ``c`` are the
    confidence-weighted centroids (a detector's world landmarks have an arbitrary origin).

    Args:
        joints_cam: (T, 21, 3) model joints in the camera frame, metres.
        landmarks3d: (T, 21, 3) metric landmarks in camera-aligned axes, metres, any origin.
        confidence: (T, 21) in [0, 1]; 0 means no evidence.
        sigma_m: Geman-McClure scale in metres.

    Returns the loss in m^2 (saturating at ``sigma_m^2`` per joint).
    """
    w = confidence[..., None]
    total = w.sum(-2, keepdim=True).clamp(min=1e-12)
    d = (joints_cam - (w * joints_cam).sum(-2, keepdim=True) / total) - (landmarks3d - (w * landmarks3d).sum(-2, keepdim=True) / total)
    per_frame = (confidence**2 * geman_mcclure((d**2).sum(-1), sigma_m)).sum(-1)
    return _masked_mean(per_frame, confidence.amax(-1) > 0)
