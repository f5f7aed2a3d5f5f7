"""Linear blend skinning for MANO-layout hand models, as pure tensor functions.

The model (Romero et al., "Embodied Hands", SIGGRAPH Asia 2017):

    v_shaped = v_template + shapedirs . betas               (shape blend shapes)
    J_rest   = J_regressor @ v_shaped                       (rest joints)
    v_posed  = v_shaped + posedirs . ((R_j - I) for j >= 1)  (pose correctives)
    v        = sum_j w_vj (G_j (v_posed - J_rest_j) + J_j)  (skinning)

where ``R_j`` are the local joint rotations, ``G_j`` their products along the
kinematic tree and ``J_j`` the posed joint positions. The root rotates about its
own rest joint ``J_rest_0`` (MANO's convention: ``v = R0 (v - J0) + J0`` for a
vertex bound to the root); a translation is added by the caller afterwards.

Shapes: any leading batch shape ``(...)``; batch shapes of shape and pose inputs
broadcast against each other (one ``betas`` for a whole clip is fine). Units are
those of the model arrays (metres for every model in this project).
"""

from __future__ import annotations

import functools
from typing import Sequence

import torch

from handmotion.geometry.checks import check_shape

Parents = Sequence[int] | torch.Tensor


def check_parents(parents: Parents) -> tuple[int, ...]:
    """Validate a parent list (root first, -1; parents before children) -> tuple of ints."""
    out = tuple(int(p) for p in (parents.tolist() if isinstance(parents, torch.Tensor) else parents))
    if not out or out[0] != -1 or any(not 0 <= p < i for i, p in enumerate(out) if i > 0):
        raise ValueError(
            f"parents must start with -1 (the root) and list every other joint after its parent, got {out}"
        )
    return out


@functools.lru_cache(maxsize=32)
def _fk_plan(parents: tuple[int, ...]) -> tuple[tuple[tuple[list[int], list[int], list[int]], ...], list[int]]:
    """Group joints by tree depth so FK runs one batched step per level.

    Returns per level > 0 (joints, their parents' positions in the running order,
    their parents) and the permutation from the running order back to joint order.
    """
    depth = [0] * len(parents)
    for j in range(1, len(parents)):
        depth[j] = depth[parents[j]] + 1
    order = [0]
    levels = []
    for d in range(1, max(depth) + 1):
        joints = [j for j in range(len(parents)) if depth[j] == d]
        par = [parents[j] for j in joints]
        levels.append((joints, [order.index(p) for p in par], par))
        order += joints
    inverse = sorted(range(len(order)), key=order.__getitem__)
    return tuple(levels), inverse


def shape_blend(betas: torch.Tensor, shapedirs: torch.Tensor) -> torch.Tensor:
    """Shape offsets: betas (..., K), shapedirs (V, 3, K) -> (..., V, 3)."""
    check_shape(shapedirs, (None, 3, "K"), "shapedirs")
    check_shape(betas, ("...", shapedirs.shape[-1]), "betas")
    num_verts = shapedirs.shape[0]
    flat = betas @ shapedirs.reshape(num_verts * 3, -1).transpose(0, 1)
    return flat.reshape(*betas.shape[:-1], num_verts, 3)


def regress_joints(J_regressor: torch.Tensor, vertices: torch.Tensor) -> torch.Tensor:
    """Joints as fixed linear combinations of vertices: (J, V), (..., V, 3) -> (..., J, 3)."""
    check_shape(J_regressor, (None, "V"), "J_regressor")
    check_shape(vertices, ("...", J_regressor.shape[1], 3), "vertices")
    return J_regressor @ vertices


def pose_features(rotmats: torch.Tensor) -> torch.Tensor:
    """MANO's pose-corrective feature: (R_j - I) flattened for the non-root joints.

    rotmats (..., J, 3, 3) local rotations -> (..., (J - 1) * 9), i.e. 135 for MANO.
    """
    check_shape(rotmats, ("...", None, 3, 3), "rotmats")
    eye = torch.eye(3, dtype=rotmats.dtype, device=rotmats.device)
    return (rotmats[..., 1:, :, :] - eye).flatten(-3)


def pose_blend(rotmats: torch.Tensor, posedirs: torch.Tensor) -> torch.Tensor:
    """Pose-corrective offsets: rotmats (..., J, 3, 3), posedirs (V, 3, (J-1)*9) -> (..., V, 3)."""
    features = pose_features(rotmats)
    check_shape(posedirs, (None, 3, features.shape[-1]), "posedirs")
    num_verts = posedirs.shape[0]
    flat = features @ posedirs.reshape(num_verts * 3, -1).transpose(0, 1)
    return flat.reshape(*features.shape[:-1], num_verts, 3)


def forward_kinematics(
    rest_joints: torch.Tensor, rotmats: torch.Tensor, parents: Parents
) -> tuple[torch.Tensor, torch.Tensor]:
    """Pose a skeleton: rest joints (..., J, 3) and local rotations (..., J, 3, 3).

    Joint ``j`` is rotated by ``G_j = G_parent R_j``; the root stays at its rest
    position and rotates about it. Returns ``(posed_joints (..., J, 3),
    global_rotmats (..., J, 3, 3))``; batch shapes of the two inputs broadcast.
    """
    plan, inverse = _fk_plan(check_parents(parents))
    num_joints = len(inverse)
    check_shape(rest_joints, ("...", num_joints, 3), "rest_joints")
    check_shape(rotmats, ("...", num_joints, 3, 3), "rotmats")
    batch = torch.broadcast_shapes(rest_joints.shape[:-2], rotmats.shape[:-3])
    rest = rest_joints.expand(*batch, num_joints, 3)
    local = rotmats.expand(*batch, num_joints, 3, 3)

    global_rot = local[..., :1, :, :]
    posed = rest[..., :1, :]
    for joints, parent_pos, par in plan:
        parent_rot = global_rot[..., parent_pos, :, :]
        bones = rest[..., joints, :] - rest[..., par, :]
        posed = torch.cat([posed, posed[..., parent_pos, :] + (parent_rot @ bones.unsqueeze(-1)).squeeze(-1)], -2)
        global_rot = torch.cat([global_rot, parent_rot @ local[..., joints, :, :]], -3)
    return posed[..., inverse, :], global_rot[..., inverse, :, :]


def skin_vertices(
    vertices: torch.Tensor,
    weights: torch.Tensor,
    global_rotmats: torch.Tensor,
    posed_joints: torch.Tensor,
    rest_joints: torch.Tensor,
) -> torch.Tensor:
    """Linear blend skinning of rest-pose vertices.

    vertices (..., V, 3) in the rest pose (shape and pose correctives applied),
    weights (V, J), global_rotmats (..., J, 3, 3), posed_joints (..., J, 3),
    rest_joints (..., J, 3) -> (..., V, 3): ``sum_j w_vj (G_j (v - rest_j) + posed_j)``.
    """
    check_shape(weights, ("V", "J"), "weights")
    num_verts, num_joints = weights.shape
    check_shape(vertices, ("...", num_verts, 3), "vertices")
    check_shape(global_rotmats, ("...", num_joints, 3, 3), "global_rotmats")
    check_shape(posed_joints, ("...", num_joints, 3), "posed_joints")
    check_shape(rest_joints, ("...", num_joints, 3), "rest_joints")
    offsets = posed_joints - (global_rotmats @ rest_joints.unsqueeze(-1)).squeeze(-1)  # (..., J, 3)
    transforms = torch.cat([global_rotmats.flatten(-2), offsets], dim=-1)  # (..., J, 12)
    blended = weights @ transforms  # (..., V, 12)
    rot = blended[..., :9].unflatten(-1, (3, 3))
    return (rot @ vertices.unsqueeze(-1)).squeeze(-1) + blended[..., 9:]


def lbs(
    betas: torch.Tensor,
    rotmats: torch.Tensor,
    v_template: torch.Tensor,
    shapedirs: torch.Tensor,
    posedirs: torch.Tensor | None,
    J_regressor: torch.Tensor,
    weights: torch.Tensor,
    parents: Parents,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The full model: betas (..., K), local rotations (..., J, 3, 3) -> (vertices (..., V, 3), joints (..., J, 3)).

    Model arrays: v_template (V, 3), shapedirs (V, 3, K), posedirs (V, 3, (J-1)*9)
    or None to skip pose correctives, J_regressor (J, V), weights (V, J), parents (J,).
    Joints are regressed from the shaped rest mesh (before pose correctives), then
    posed by forward kinematics, as in MANO. No translation is applied.
    """
    check_shape(v_template, ("V", 3), "v_template")
    v_shaped = v_template + shape_blend(betas, shapedirs)
    rest_joints = regress_joints(J_regressor, v_shaped)
    posed_joints, global_rotmats = forward_kinematics(rest_joints, rotmats, parents)
    v_rest = v_shaped if posedirs is None else v_shaped + pose_blend(rotmats, posedirs)
    vertices = skin_vertices(v_rest, weights, global_rotmats, posed_joints, rest_joints)
    return vertices, posed_joints
