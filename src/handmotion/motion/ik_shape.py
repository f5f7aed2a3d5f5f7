"""Betas from the pose-invariant distances of observed joints: the bone lengths and the
distances between the rigid palm joints, matched by Gauss-Newton under the Gaussian
shape prior (step 1 of motion/ik.py's method).

Noise on the joints lengthens every distance on average: with independent isotropic
noise of variance s^2 per axis on each joint, a distance d is observed as |b + n| with
n ~ N(0, 2 s^2 I), so E[|b + n|^2] = d^2 + 6 s^2 while the observed distance varies over
frames by Var ~ 2 s^2 (its component along the bone). ``debias_noise`` therefore matches
sqrt(mean(d_obs^2) - 3 Var(d_obs)) per pair (at least a quarter of the mean distance),
which removes that lengthening for pose-invariant pairs (their true distance does not
change over frames, so their variance is noise); without it, the mean distance.
"""

from __future__ import annotations

import torch

from handmotion.hand.joints import NUM_MANO_JOINTS
from handmotion.motion.ik_kinematics import Kinematics, chain_children, keypoint_indices

#: Joints rigidly attached to the root in MANO's tree: their distances do not depend on the pose.
RIGID_PALM_NAMES = ("wrist", "thumb1", "index1", "middle1", "ring1", "pinky1")


def length_pairs() -> tuple[list[int], list[int]]:
    """Pose-invariant keypoint pairs (MANO21): all pairs of rigid palm joints and every finger bone."""
    palm = keypoint_indices(RIGID_PALM_NAMES)
    a = [palm[i] for i in range(len(palm)) for j in range(i + 1, len(palm))]
    b = [palm[j] for i in range(len(palm)) for j in range(i + 1, len(palm))]
    for j, child in zip(range(1, NUM_MANO_JOINTS), chain_children()):
        a.append(j)
        b.append(child)
    return a, b


def observed_distances(dist: torch.Tensor, pair_w: torch.Tensor, debias_noise: bool) -> torch.Tensor:
    """(P,) the distance of each pair from its per-frame distances ``dist`` (T, P) weighted
    by ``pair_w`` (T, P): the weighted mean, or with ``debias_noise`` the noise-corrected
    root mean square of the module docstring (metres)."""
    total = pair_w.sum(0).clamp(min=1e-12)
    mean = (pair_w * dist).sum(0) / total
    if not debias_noise:
        return mean
    mean_sq = (pair_w * dist**2).sum(0) / total
    var = (mean_sq - mean**2).clamp(min=0.0)
    return torch.sqrt(torch.maximum(mean_sq - 3.0 * var, (0.25 * mean) ** 2))


def betas_from_lengths(kin: Kinematics, target: torch.Tensor, w: torch.Tensor, prior_weight: float,
                       iterations: int, debias_noise: bool = False) -> torch.Tensor:
    """(K,) betas whose rest distances match the distances of ``target`` (T, 21, 3)
    metres, MANO21 order, weighted by ``w`` (T, 21) (``observed_distances``): Gauss-Newton
    with ``prior_weight`` per unit^2 of betas, at most ``iterations`` steps."""
    a, b = length_pairs()
    pair_w = torch.minimum(w[:, a], w[:, b])  # (T, P)
    dist = torch.linalg.vector_norm(target[:, a] - target[:, b], dim=-1)
    observed = observed_distances(dist, pair_w, debias_noise)
    c = pair_w.sum(0) / target.shape[0]  # mean weight per frame
    basis_j, basis_t = kin.shape_basis()
    rest0 = torch.cat(kin.rest(target.new_zeros(kin.num_betas)), dim=-2)  # (21, 3)
    basis = torch.cat([basis_j, basis_t], dim=-2).permute(1, 2, 0)  # (21, 3, K)
    betas = target.new_zeros(kin.num_betas)
    lam = prior_weight
    eye = torch.eye(kin.num_betas, dtype=target.dtype, device=target.device)
    for _ in range(iterations):
        rest = rest0 + basis @ betas
        diff = rest[a] - rest[b]
        length = torch.linalg.vector_norm(diff, dim=-1)
        u = diff / length[:, None].clamp(min=1e-12)
        J = torch.einsum("pc,pck->pk", u, basis[a] - basis[b])
        r = length - observed
        H = J.T @ (c[:, None] * J) + lam * eye
        g = J.T @ (c * r) + lam * betas
        delta = -torch.linalg.solve(H, g)
        betas = betas + delta
        if float(delta.abs().max()) < 1e-10:
            break
    return betas
