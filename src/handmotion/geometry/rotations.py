"""Rotation conversions and distances, any leading batch shape ``(...)``.

Conventions (DESIGN.md): axis-angle ``(..., 3)`` for storage, rotation matrices
``(..., 3, 3)`` inside models, 6D = the first two *columns* of the matrix laid out
as ``[R[:, 0], R[:, 1]]`` ``(..., 6)``, quaternions XYZW (roma's order) only where
roma needs them. One function per conversion; small-angle safety comes from roma's
Taylor branches.
"""

from __future__ import annotations

import roma
import torch

from handmotion.geometry.checks import check_shape


def axis_angle_to_rotmat(axis_angle: torch.Tensor) -> torch.Tensor:
    """(..., 3) axis-angle in radians -> (..., 3, 3) rotation matrices."""
    check_shape(axis_angle, ("...", 3), "axis_angle")
    return roma.rotvec_to_rotmat(axis_angle)


def rotmat_to_axis_angle(rotmat: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotation matrices -> (..., 3) axis-angle, angle in [0, pi]."""
    check_shape(rotmat, ("...", 3, 3), "rotmat")
    return roma.rotmat_to_rotvec(rotmat)


def rotmat_to_rot6d(rotmat: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 6): the first two columns, ``[R[:, 0], R[:, 1]]``."""
    check_shape(rotmat, ("...", 3, 3), "rotmat")
    return torch.cat([rotmat[..., :, 0], rotmat[..., :, 1]], dim=-1)


def rot6d_to_rotmat(rot6d: torch.Tensor) -> torch.Tensor:
    """(..., 6) -> (..., 3, 3) by Gram-Schmidt on the two columns (Zhou et al. 2019)."""
    check_shape(rot6d, ("...", 6), "rot6d")
    cols = torch.stack([rot6d[..., :3], rot6d[..., 3:]], dim=-1)  # (..., 3, 2)
    return roma.special_gramschmidt(cols)


def axis_angle_to_rot6d(axis_angle: torch.Tensor) -> torch.Tensor:
    """(..., 3) axis-angle -> (..., 6) 6D rotation."""
    return rotmat_to_rot6d(axis_angle_to_rotmat(axis_angle))


def rot6d_to_axis_angle(rot6d: torch.Tensor) -> torch.Tensor:
    """(..., 6) 6D rotation -> (..., 3) axis-angle."""
    return rotmat_to_axis_angle(rot6d_to_rotmat(rot6d))


def axis_angle_to_quat_xyzw(axis_angle: torch.Tensor) -> torch.Tensor:
    """(..., 3) axis-angle -> (..., 4) unit quaternion, XYZW (roma's order)."""
    check_shape(axis_angle, ("...", 3), "axis_angle")
    return roma.rotvec_to_unitquat(axis_angle)


def quat_xyzw_to_axis_angle(quat_xyzw: torch.Tensor) -> torch.Tensor:
    """(..., 4) unit quaternion XYZW -> (..., 3) axis-angle."""
    check_shape(quat_xyzw, ("...", 4), "quat_xyzw")
    return roma.unitquat_to_rotvec(quat_xyzw)


def rotmat_to_quat_xyzw(rotmat: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 4) unit quaternion XYZW."""
    check_shape(rotmat, ("...", 3, 3), "rotmat")
    return roma.rotmat_to_unitquat(rotmat)


def quat_xyzw_to_rotmat(quat_xyzw: torch.Tensor) -> torch.Tensor:
    """(..., 4) unit quaternion XYZW -> (..., 3, 3)."""
    check_shape(quat_xyzw, ("...", 4), "quat_xyzw")
    return roma.unitquat_to_rotmat(quat_xyzw)


def geodesic_distance(rotmat_a: torch.Tensor, rotmat_b: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3), (..., 3, 3) -> (...) angle of ``R_a^T R_b`` in radians, in [0, pi].

    Computed with atan2 of the skew and trace parts, which keeps finite gradients
    near 0 and pi where ``acos`` of the trace does not.
    """
    check_shape(rotmat_a, ("...", 3, 3), "rotmat_a")
    check_shape(rotmat_b, ("...", 3, 3), "rotmat_b")
    rel = rotmat_a.transpose(-1, -2) @ rotmat_b
    cos = (rel[..., 0, 0] + rel[..., 1, 1] + rel[..., 2, 2] - 1.0) * 0.5
    sin = torch.linalg.vector_norm(sine_axis(rel), dim=-1)
    return torch.atan2(sin, cos)


def sine_axis(rotmat: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 3) the vector of the skew part ``(R - R^T) / 2`` of a rotation:
    its axis times the sine of its angle (dimensionless; smooth everywhere, unlike the axis)."""
    check_shape(rotmat, ("...", 3, 3), "rotmat")
    return 0.5 * torch.stack([rotmat[..., 2, 1] - rotmat[..., 1, 2], rotmat[..., 0, 2] - rotmat[..., 2, 0],
                              rotmat[..., 1, 0] - rotmat[..., 0, 1]], dim=-1)
