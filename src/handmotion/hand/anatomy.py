"""Anatomical joint angles (flexion, abduction, twist) for the 15 articulated hand joints.

The 15 joints are in MANO order (index1-3, middle1-3, pinky1-3, ring1-3, thumb1-3; the
wrist, joint 0 of the 16-joint tree, is not articulated here). Angles are an array
``(..., 15, 3)`` of ``(flexion, abduction, twist)`` in radians, mapped *linearly* to the
hand layer's axis-angle through per-joint orthonormal axes::

    axis_angle[..., j, :] = axes[j] @ angles[..., j, :]

The columns of ``axes[j]`` are the unit flexion axis, abduction axis and twist axis of
joint ``j`` in the world-aligned rest frame, which is also the joint's local frame
because the rest pose has identity local rotations (MANO's flat hand, openhand).

Axis construction (right hands, as everywhere inside the prior and the optimiser):

- twist axis ``t``: the bone direction ``child - joint``; a distal joint (no child in the
  16-joint tree) uses its parent bone ``joint - parent``.
- palmar direction ``p``: for the four fingers the palm normal, pointing out of the palm,
  ``normalize((index1 - wrist) x (pinky1 - wrist))``. For the thumb, ``p`` is the palm
  normal turned toward the ulnar direction (index1 -> pinky1) by ``THUMB_PALMAR_TO_ULNAR``:
  90 deg at thumb1 (CMC), so CMC flexion sweeps the thumb in the plane of the palm toward
  the little finger and CMC abduction is palmar abduction (the clinical CMC convention);
  45 deg at thumb2 (MCP) and thumb3 (IP), whose flexion curls the tip down *and across*
  the palm, because the thumb's nail faces half sideways in the flat hand. Together they
  give opposition and the thumb-index pinch (CMC flexion + palmar abduction + MCP/IP
  flexion).
- flexion axis ``f = normalize(t x p)``: a positive rotation about ``f`` turns the bone
  toward ``p`` (for openhand/MANO right hands, ``f`` is about +z for the four fingers).
- abduction axis ``a = t x f``: a positive rotation turns the bone toward ``f``, which for
  the four fingers is the radial (thumb) side; for the thumb's CMC it is out of the palm
  (palmar abduction).

So ``[f, a, t]`` is a right-handed orthonormal frame (``f x a = t``) and twist is a
right-handed rotation about the bone.

Range of motion: ``ROM_LIMITS`` (active range per joint and angle) and ``rom_violation``;
functional ranges (the range used in daily activities) as named constants. Sources (as
collected in the project's facts sheet, shared/reference/facts-hand-anatomy-and-formats.md):
Eaton's active ROM table, measured maximal adjacent-finger spread, Bain et al. 2015 and
Hume et al. 1990 (functional ROM). Where no measured number exists, the value is an engineering
bound marked ``[assumption]``.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import torch

from handmotion.geometry.checks import check_shape
from handmotion.hand.joints import HAND_POSE_JOINT_NAMES, MANO_FINGERS, MANO_JOINT_NAMES, MANO_PARENTS

ANGLE_NAMES = ("flexion", "abduction", "twist")

# Rows of the 15-joint arrays per finger, from the palm outwards (joint j of the tree is row j - 1).
FINGER_ROWS: dict[str, tuple[int, ...]] = {
    finger: tuple(HAND_POSE_JOINT_NAMES.index(f"{finger}{k}") for k in (1, 2, 3)) for finger in MANO_FINGERS
}
_WRIST, _INDEX1, _PINKY1 = (MANO_JOINT_NAMES.index(n) for n in ("wrist", "index1", "pinky1"))

#: Per thumb joint (thumb1 = CMC, thumb2 = MCP, thumb3 = IP): how far the thumb's flexion
#: direction is turned from the palm normal toward the ulnar side, radians (module docstring).
THUMB_PALMAR_TO_ULNAR: tuple[float, ...] = tuple(float(np.deg2rad(a)) for a in (90.0, 45.0, 45.0))


def _deg(lo: float, hi: float) -> tuple[float, float]:
    return float(np.deg2rad(lo)), float(np.deg2rad(hi))


# Active range of motion, degrees -> radians, (min, max) per (flexion, abduction, twist).
# Positive flexion curls toward the palm; positive abduction moves toward the radial
# (thumb) side for the fingers and away from the index for the thumb.
_MCP_FLEX = _deg(-45.0, 90.0)  # Eaton: MCP 45 deg hyperextension / 90 deg flexion
_PIP_FLEX = _deg(0.0, 100.0)  # Eaton: PIP 0 / 100
_DIP_FLEX = _deg(0.0, 80.0)  # Eaton: DIP 0 / 80
_HINGE_ABD = _deg(-5.0, 5.0)  # PIP/DIP/IP are hinges: +-5 deg tolerance [assumption]
_MCP_TWIST = _deg(-10.0, 10.0)  # MCP axial rotation, small [assumption]
_HINGE_TWIST = _deg(-5.0, 5.0)  # PIP/DIP/IP axial rotation, small [assumption]
# MCP abduction from measured adjacent-finger maximal spread (facts sheet), mean + 2 SD
# on the side away from the middle finger; 10 deg of crossing toward it [assumption].
_INDEX_ABD = _deg(-10.0, 17.2 + 2 * 2.6)  # index-middle spread 17.2 +- 2.6 deg
_MIDDLE_ABD = _deg(-(14.3 + 2 * 2.3), 17.2 + 2 * 2.6)  # middle-ring 14.3 +- 2.3; index-middle
_RING_ABD = _deg(-(14.3 + 2 * 2.3), 10.0)  # middle-ring spread 14.3 +- 2.3 deg
_PINKY_ABD = _deg(-(32.1 + 2 * 7.0), 10.0)  # ring-little spread 32.1 +- 7.0 deg
# Thumb (MANO thumb1 ~ CMC, thumb2 = MCP, thumb3 = IP).
# CMC flexion is in the plane of the palm (toward the little finger), CMC abduction is palmar
# abduction (out of the palm plane); the rest thumb already sits ~43 deg radially from the index.
_CMC_FLEX = _deg(-20.0, 50.0)  # -20: Eaton radial abduction 60 deg from the index minus rest ~43; +50 across the palm [assumption]
_CMC_ABD = _deg(-10.0, 45.0)  # Eaton: CMC palmar abduction 45 deg; -10 dorsal [assumption]
_CMC_TWIST = _deg(-25.0, 25.0)  # CMC axial rotation (pronation in opposition) [assumption]
_THUMB_MCP_FLEX = _deg(-10.0, 55.0)  # Eaton: thumb MCP -10 / 55
_THUMB_MCP_ABD = _deg(-10.0, 10.0)  # thumb MCP radial/ulnar deviation [assumption]
_THUMB_IP_FLEX = _deg(-15.0, 80.0)  # Eaton: thumb IP -15 / 80


def _finger_rom(abd: tuple[float, float]) -> list[list[tuple[float, float]]]:
    return [
        [_MCP_FLEX, abd, _MCP_TWIST],
        [_PIP_FLEX, _HINGE_ABD, _HINGE_TWIST],
        [_DIP_FLEX, _HINGE_ABD, _HINGE_TWIST],
    ]


_ROM_BY_FINGER = {
    "index": _finger_rom(_INDEX_ABD),
    "middle": _finger_rom(_MIDDLE_ABD),
    "ring": _finger_rom(_RING_ABD),
    "pinky": _finger_rom(_PINKY_ABD),
    "thumb": [
        [_CMC_FLEX, _CMC_ABD, _CMC_TWIST],
        [_THUMB_MCP_FLEX, _THUMB_MCP_ABD, _MCP_TWIST],
        [_THUMB_IP_FLEX, _HINGE_ABD, _HINGE_TWIST],
    ],
}


def _rom_limits() -> np.ndarray:
    limits = np.zeros((len(HAND_POSE_JOINT_NAMES), len(ANGLE_NAMES), 2))
    for finger, rows in FINGER_ROWS.items():
        limits[list(rows)] = _ROM_BY_FINGER[finger]
    limits.setflags(write=False)
    return limits


#: (15, 3, 2) radians, (min, max) of (flexion, abduction, twist) per joint, MANO order.
ROM_LIMITS: np.ndarray = _rom_limits()

# Functional flexion (the range used in daily activities), radians (min, max).
# Bain et al. 2015: MCP 19-71 deg, PIP 23-87 deg, DIP 10-64 deg.
FUNCTIONAL_FLEXION_RANGE = {
    "mcp": _deg(19.0, 71.0),
    "pip": _deg(23.0, 87.0),
    "dip": _deg(10.0, 64.0),
}
# Hume et al. 1990: mean functional flexion, radians.
FUNCTIONAL_FLEXION_MEAN = {
    "mcp": float(np.deg2rad(61.0)),
    "pip": float(np.deg2rad(60.0)),
    "dip": float(np.deg2rad(39.0)),
    "thumb_mcp": float(np.deg2rad(21.0)),
    "thumb_ip": float(np.deg2rad(18.0)),
}
# DIP flexion is about 2/3 of PIP flexion in free motion (facts sheet, [V]).
DIP_PIP_COUPLING = 2.0 / 3.0


def _unit(v: torch.Tensor) -> torch.Tensor:
    norm = torch.linalg.vector_norm(v, dim=-1, keepdim=True)
    if bool((norm <= torch.finfo(v.dtype).eps).any()):
        raise ValueError("joint_axes: degenerate rest joints (zero-length bone or parallel axes)")
    return v / norm


def joint_axes(rest_joints: torch.Tensor, parents: Sequence[int] = MANO_PARENTS) -> torch.Tensor:
    """Per-joint anatomical axes of a right hand in its rest pose.

    Args:
        rest_joints: (..., 16, 3) rest joint positions in MANO order (metres; only
            directions matter).
        parents: the 16-joint kinematic tree (MANO's by default); each of joints 1-15
            must have at most one child.

    Returns:
        (..., 15, 3, 3) axes; columns are the unit flexion, abduction and twist axes
        (a right-handed orthonormal frame, see the module docstring).
    """
    check_shape(rest_joints, ("...", 16, 3), "rest_joints")
    if len(parents) != 16:
        raise ValueError(f"parents: expected 16 entries, got {len(parents)}")
    palm_normal = _unit(
        torch.linalg.cross(
            rest_joints[..., _INDEX1, :] - rest_joints[..., _WRIST, :],
            rest_joints[..., _PINKY1, :] - rest_joints[..., _WRIST, :],
        )
    )
    ulnar = rest_joints[..., _PINKY1, :] - rest_joints[..., _INDEX1, :]
    ulnar = _unit(ulnar - (ulnar * palm_normal).sum(-1, keepdim=True) * palm_normal)
    palmar = {
        row + 1: np.cos(turn) * palm_normal + np.sin(turn) * ulnar
        for row, turn in zip(FINGER_ROWS["thumb"], THUMB_PALMAR_TO_ULNAR)
    }
    frames = []
    for j in range(1, 16):
        children = [k for k, p in enumerate(parents) if p == j]
        if len(children) > 1:
            raise ValueError(f"parents: joint {j} has {len(children)} children, expected at most 1")
        if children:
            bone = rest_joints[..., children[0], :] - rest_joints[..., j, :]
        else:
            bone = rest_joints[..., j, :] - rest_joints[..., parents[j], :]
        twist = _unit(bone)
        flexion = _unit(torch.linalg.cross(twist, palmar.get(j, palm_normal)))
        abduction = torch.linalg.cross(twist, flexion)
        frames.append(torch.stack([flexion, abduction, twist], dim=-1))
    return torch.stack(frames, dim=-3)


def anatomical_to_axis_angle(angles: torch.Tensor, axes: torch.Tensor) -> torch.Tensor:
    """(..., 15, 3) (flexion, abduction, twist) radians -> (..., 15, 3) axis-angle.

    ``axes`` is ``(15, 3, 3)`` or broadcastable to ``(..., 15, 3, 3)`` (from ``joint_axes``).
    """
    check_shape(angles, ("...", 15, 3), "angles")
    check_shape(axes, ("...", 15, 3, 3), "axes")
    return (axes.to(angles) @ angles.unsqueeze(-1)).squeeze(-1)


def axis_angle_to_anatomical(axis_angle: torch.Tensor, axes: torch.Tensor) -> torch.Tensor:
    """(..., 15, 3) axis-angle -> (..., 15, 3) (flexion, abduction, twist) radians.

    The exact inverse of ``anatomical_to_axis_angle`` (the axes are orthonormal, so the
    inverse is the transpose).
    """
    check_shape(axis_angle, ("...", 15, 3), "axis_angle")
    check_shape(axes, ("...", 15, 3, 3), "axes")
    return (axes.to(axis_angle).transpose(-1, -2) @ axis_angle.unsqueeze(-1)).squeeze(-1)


def rom_violation(angles: torch.Tensor) -> torch.Tensor:
    """(..., 15, 3) anatomical angles -> (..., 15, 3) radians outside ``ROM_LIMITS`` (0 inside)."""
    check_shape(angles, ("...", 15, 3), "angles")
    limits = torch.tensor(ROM_LIMITS, dtype=angles.dtype, device=angles.device)
    below = torch.relu(limits[..., 0] - angles)
    above = torch.relu(angles - limits[..., 1])
    return below + above
