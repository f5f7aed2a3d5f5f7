"""Inverse kinematics: hand parameters from 3D joint positions, batched over frames.

``fit_ik`` fits ``global_orient``, ``hand_pose``, ``transl`` per frame and one ``betas``
per sequence to 21 joints (OpenPose order, metres) by minimising

    E = mean_t [ sum_k w_tk |p_tk - y_tk|^2 + rom_weight |rom_violation(a_t)|^2
                 + pose_prior_weight |(flexion, abduction)_t|^2 + twist_weight |twist_t|^2 ]
        + betas_prior_weight |betas|^2

where ``p`` are the model's joints (``HandModel.joints_only``), ``a`` the anatomical
angles (``hand.anatomy``) and the betas prior is the Gaussian of MANO-style shape spaces.
Twist about a distal bone does not move any joint: the twist term pins it to 0.

Method (all frames in parallel; frames are independent given betas):

1. betas, when not given: fitted to the pose-invariant distances of the data (bone
   lengths and the distances between the rigid palm joints), Gauss-Newton with the prior;
2. analytic start per frame: global orientation and translation from the palm joints
   (wrist and the four finger MCPs) by ``geometry.umeyama`` against the rest joints, then
   along each finger chain the smallest rotation taking the rest bone onto the observed one;
3. Levenberg-Marquardt on every frame at once, with the analytic (geometric) Jacobian of
   the kinematic chain: ``d p_k = (G_i J_r(theta_i) dtheta_i) x (p_k - p_i)`` for every
   joint ``i`` above keypoint ``k`` (fingertips, skinned vertices, take the weighted lever
   arms of their skinning joints; pose correctives, absent in openhand, are left out of
   the Jacobian but not of the residual);
4. free betas: ``betas_rounds`` alternations of an exact linear least-squares update of
   betas and the translations given the rotations, and a warm-started LM refinement;
5. temporal warm starts: a frame whose cost is much higher than its predecessor's is
   restarted from the predecessor's solution and keeps whichever is better
   (``warm_sweeps`` sweeps).

``ik_from_landmarks`` is the video pipeline's per-frame initial estimate: IK on
hand-centred metric landmarks, then the camera-frame translation per frame in closed
form from the 2D keypoints and K (``translation_from_keypoints2d``).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from typing import Any

import numpy as np
import torch

from handmotion.geometry.align import umeyama
from handmotion.geometry.camera import check_intrinsics
from handmotion.geometry.checks import check_shape
from handmotion.geometry.interpolate import fill_gaps_axis_angle, fill_gaps_linear
from handmotion.geometry.rotations import axis_angle_to_rotmat, rotmat_to_axis_angle
from handmotion.hand.anatomy import ROM_LIMITS, axis_angle_to_anatomical, joint_axes, rom_violation
from handmotion.hand.joints import MANO21_JOINT_NAMES, MANO21_TO_OPENPOSE, MANO_JOINT_NAMES, OPENPOSE_TO_MANO21
from handmotion.hand.lbs import check_parents, forward_kinematics, pose_blend
from handmotion.hand.mirror import mirror_hand_model, mirror_points
from handmotion.motion.motion import SIDES, HandMotion

log = logging.getLogger(__name__)

NUM_KEYPOINTS = 21
NUM_JOINTS = 16
NUM_FRAME_PARAMS = 3 + 3 + 45  # transl, global rotation increment, hand_pose
#: The rigid palm joints used for the analytic global orientation (the thumb CMC moves in real hands).
PALM_JOINT_NAMES = ("wrist", "index1", "middle1", "ring1", "pinky1")
#: Joints rigidly attached to the root in MANO's tree: their distances do not depend on the pose.
RIGID_PALM_NAMES = ("wrist", "thumb1", "index1", "middle1", "ring1", "pinky1")


@dataclasses.dataclass(frozen=True)
class IKConfig:
    """Inverse-kinematics settings. Energies are per frame in m^2 (data) and rad^2 (angles)."""

    init_iterations: int = 6  # LM iterations from the analytic start (every frame)
    warm_iterations: int = 3  # LM iterations of every warm-started pass (after a betas update, restarts)
    betas_rounds: int = 1  # alternations betas/translation update <-> pose refinement (free betas only)
    warm_sweeps: int = 2  # temporal sweeps restarting poor frames from their predecessor
    restart_cost_ratio: float = 4.0  # a frame is restarted when its cost exceeds this times its predecessor's ...
    restart_cost_floor_m2: float = 1e-6  # ... plus this (m^2)
    damping: float = 1e-4  # initial LM damping, relative to the diagonal of J^T J
    step_tolerance: float = 1e-9  # stop a pass when no frame's step exceeds this (m or rad)
    rom_weight: float = 1e-2  # per rad^2 outside the active range of motion (anatomy.rom_violation)
    pose_prior_weight: float = 1e-7  # per rad^2 of flexion and abduction (towards the flat hand)
    twist_weight: float = 1e-6  # per rad^2 of twist about the bone (unobservable for distal joints)
    betas_prior_weight: float = 1e-6  # per unit^2 of betas (standard normal shape prior)
    betas_length_iterations: int = 10  # Gauss-Newton iterations of the bone-length betas fit
    chunk_size: int = 2048  # frames per batched solve (memory: ~60 kB per frame)
    min_observed_joints: int = 4  # frames with fewer weighted joints are filled from neighbours, valid=False

    def __post_init__(self) -> None:
        for name in ("init_iterations", "warm_iterations", "betas_rounds", "warm_sweeps", "betas_length_iterations"):
            if getattr(self, name) < 0:
                raise ValueError(f"IKConfig.{name} must be >= 0, got {getattr(self, name)}")
        if self.chunk_size < 1 or self.min_observed_joints < 1:
            raise ValueError("IKConfig.chunk_size and min_observed_joints must be >= 1")
        for name in ("rom_weight", "pose_prior_weight", "twist_weight", "betas_prior_weight", "damping"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"IKConfig.{name} must be >= 0, got {getattr(self, name)}")


@dataclasses.dataclass(frozen=True)
class IKResult:
    """motion: the fitted HandMotion (``side`` as asked); residual_m (T, 21): distance of every
    fitted joint to its target (OpenPose order, masked joints included); iterations: LM
    iterations run per frame over all passes; timings_s: seconds per phase and in total."""

    motion: HandMotion
    residual_m: torch.Tensor
    iterations: int
    timings_s: dict[str, float]

    @property
    def frames_per_second(self) -> float:
        return self.motion.num_frames / max(self.timings_s["total"], 1e-12)


# --- kinematics ------------------------------------------------------------------------------


class _Kinematics:
    """The model's joint-space arrays (float64, MANO21 keypoint order) and tree tables."""

    def __init__(self, model: Any, dtype: torch.dtype, device: torch.device) -> None:
        def get(name: str) -> torch.Tensor:
            return getattr(model, name).to(dtype=dtype, device=device)

        self.parents = check_parents(model.parents)
        tips = model.fingertip_vertex_ids
        self.J_template, self.J_shapedirs = get("J_template"), get("J_shapedirs")  # (16, 3), (16, 3, K)
        self.tip_template, self.tip_shapedirs = get("v_template")[tips], get("shapedirs")[tips]  # (5, 3), (5, 3, K)
        self.tip_weights = get("weights")[tips]  # (5, 16)
        self.tip_posedirs = get("posedirs")[tips] if model.has_pose_correctives else None
        self.num_betas = self.J_shapedirs.shape[-1]
        # desc[i, j] = 1 when joint j is joint i or below it in the tree
        desc = torch.eye(NUM_JOINTS, dtype=dtype, device=device)
        for j in range(1, NUM_JOINTS):
            p = self.parents[j]
            while p >= 0:
                desc[p, j] = 1.0
                p = self.parents[p]
        # Per finger (MANO order, the hand_pose row blocks): the joints that move its keypoints
        # (root + its three joints) and its keypoints (three joints + tip), MANO21 indices.
        fingers = [MANO_JOINT_NAMES[j][:-1] for j in range(1, NUM_JOINTS, 3)]
        self.finger_joints = torch.tensor([[0] + [MANO_JOINT_NAMES.index(f"{f}{k}") for k in (1, 2, 3)] for f in fingers], device=device)
        self.finger_keypoints = torch.tensor(
            [[MANO21_JOINT_NAMES.index(f"{f}{k}") for k in (1, 2, 3)] + [MANO21_JOINT_NAMES.index(f"{f}_tip")] for f in fingers],
            device=device,
        )
        self.finger_tips = self.finger_keypoints[:, 3] - NUM_JOINTS  # rows of the tip arrays
        # joint keypoint r of a finger is moved by finger joint c when c is above it (root: all)
        fj, fk = self.finger_joints, self.finger_keypoints
        self.finger_joint_mask = desc[fj[:, None, :], fk[:, :3, None]].unsqueeze(-1)  # (5, 3 r, 4 c, 1)
        # fingertip lever-arm coefficients over the finger's own joints: weights on other
        # fingers' joints stay in the residual but are left out of the Jacobian
        own = torch.zeros(5, NUM_JOINTS, dtype=dtype, device=device)
        own[torch.arange(5, device=device)[:, None], fj] = 1.0
        tip_w = self.tip_weights[self.finger_tips] * own  # (5 fingers, 16)
        dropped = float((self.tip_weights[self.finger_tips] - tip_w).abs().max())
        if dropped > 0:
            log.warning("fit_ik: fingertip skinning weights up to %.3f on other fingers' joints are left out of the Jacobian", dropped)
        coeff = desc[fj][:, :, :] * tip_w[:, None, :]  # (5, 4 c, 16 j): joint c moves the part skinned to j
        self.tip_arm_coeff = coeff
        self.tip_arm_sum = coeff.sum(-1)  # (5, 4)

    def rest(self, betas: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """betas (..., K) -> rest joints (..., 16, 3) and rest fingertip vertices (..., 5, 3)."""
        return (
            self.J_template + torch.einsum("...k,jck->...jc", betas, self.J_shapedirs),
            self.tip_template + torch.einsum("...k,jck->...jc", betas, self.tip_shapedirs),
        )

    def shape_basis(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-beta rest offsets: joints (K, 16, 3), fingertip vertices (K, 5, 3)."""
        return self.J_shapedirs.permute(2, 0, 1), self.tip_shapedirs.permute(2, 0, 1)

    def pose(
        self, rest: torch.Tensor, tip_rest: torch.Tensor, rotmats: torch.Tensor, correctives: bool = True
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Keypoints of posed skeletons, the composition ``HandModel.joints_only`` uses.

        rest (..., 16, 3), tip_rest (..., 5, 3), local rotmats (..., 16, 3, 3) ->
        keypoints (..., 21, 3) MANO21 order without translation, posed joints (..., 16, 3),
        global rotmats (..., 16, 3, 3), tip vertices as moved by each joint (..., 5, 16, 3).
        Linear in (rest, tip_rest) when ``correctives`` is False.
        """
        posed, G = forward_kinematics(rest, rotmats, self.parents)
        if correctives and self.tip_posedirs is not None:
            tip_rest = tip_rest + pose_blend(rotmats, self.tip_posedirs)
        arms = tip_rest.unsqueeze(-2) - rest.unsqueeze(-3)  # (..., 5, 16, 3)
        moved = torch.einsum("...jcd,...mjd->...mjc", G, arms) + posed.unsqueeze(-3)
        tips = torch.einsum("mj,...mjc->...mc", self.tip_weights, moved)
        return torch.cat([posed, tips], dim=-2), posed, G, moved


def _skew_sq_coeffs(angle: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(1 - cos x) / x^2 and (x - sin x) / x^3 with Taylor branches near 0."""
    small = angle < 1e-3
    safe = torch.where(small, torch.ones_like(angle), angle)
    a2 = angle * angle
    c1 = torch.where(small, 0.5 - a2 / 24.0, (1.0 - torch.cos(safe)) / (safe * safe))
    c2 = torch.where(small, 1.0 / 6.0 - a2 / 120.0, (safe - torch.sin(safe)) / (safe * safe * safe))
    return c1, c2


def right_jacobian_so3(axis_angle: torch.Tensor) -> torch.Tensor:
    """(..., 3) -> (..., 3, 3) ``J_r`` with ``exp(theta + d) ~ exp(theta) exp(J_r(theta) d)``."""
    check_shape(axis_angle, ("...", 3), "axis_angle")
    c1, c2 = _skew_sq_coeffs(torch.linalg.vector_norm(axis_angle, dim=-1))
    x, y, z = axis_angle.unbind(-1)
    zero = torch.zeros_like(x)
    S = torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], dim=-1).unflatten(-1, (3, 3))
    eye = torch.eye(3, dtype=axis_angle.dtype, device=axis_angle.device)
    return eye - c1[..., None, None] * S + c2[..., None, None] * (S @ S)


def _finger_jacobians(
    kin: _Kinematics, posed: torch.Tensor, G: torch.Tensor, moved: torch.Tensor, theta: torch.Tensor
) -> torch.Tensor:
    """(B, 5, 12, 15): per finger, d (its 4 keypoints, xyz) / d (transl, global increment, its 3 joints).

    Column block of joint i for keypoint k: ``-[arm_ki]_x M_i`` with ``M_0 = G_0`` (global
    increment) and ``M_i = G_i J_r(theta_i)``; the arm is ``p_k - p_i`` for joints and the
    skinning-weighted lever arm for fingertips. The wrist keypoint depends on transl only.
    """
    B = posed.shape[0]
    fj, fk = kin.finger_joints, kin.finger_keypoints
    joint_arms = kin.finger_joint_mask * (posed[:, fk[:, :3], None] - posed[:, fj[:, None, :]])  # (B, 5, 3, 4, 3)
    tip_moved = moved[:, kin.finger_tips]  # (B, 5, 16, 3)
    tip_arms = torch.einsum("fcj,bfjx->bfcx", kin.tip_arm_coeff, tip_moved) - kin.tip_arm_sum[..., None] * posed[:, fj]
    arms = torch.cat([joint_arms, tip_arms[:, :, None]], dim=2)  # (B, 5, 4 r, 4 c, 3)
    M = torch.cat([G[:, :1], G[:, 1:] @ right_jacobian_so3(theta)], dim=1)[:, fj]  # (B, 5, 4 c, 3, 3)
    cols = M.transpose(-1, -2)[:, :, None]  # (B, 5, 1, 4 c, 3 d, 3)
    J_rot = torch.linalg.cross(cols, arms[..., None, :].expand(-1, -1, -1, -1, 3, -1))  # (B, 5, 4 r, 4 c, 3 d, 3 a)
    J_rot = J_rot.permute(0, 1, 2, 5, 3, 4).reshape(B, 5, 12, 12)
    J_t = torch.eye(3, dtype=posed.dtype, device=posed.device).repeat(4, 1).expand(B, 5, -1, -1)
    return torch.cat([J_t, J_rot], dim=-1)


# --- the per-frame problem ---------------------------------------------------------------------


@dataclasses.dataclass
class _State:
    """Per-frame unknowns and their evaluation: R_g (B, 3, 3), theta (B, 15, 3), transl (B, 3)."""

    R_g: torch.Tensor
    theta: torch.Tensor
    transl: torch.Tensor
    cost: torch.Tensor | None = None
    cache: tuple[torch.Tensor, ...] | None = None  # keypoints, posed, G, moved

    def select(self, mask: torch.Tensor, other: "_State") -> "_State":
        """Frames where ``mask`` from ``other``, the rest from self."""
        def pick(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
            return torch.where(mask.reshape(-1, *([1] * (a.dim() - 1))), b, a)

        return _State(
            pick(self.R_g, other.R_g), pick(self.theta, other.theta), pick(self.transl, other.transl),
            pick(self.cost, other.cost), tuple(pick(a, b) for a, b in zip(self.cache, other.cache)),
        )

    def index(self, idx: torch.Tensor | slice) -> "_State":
        return _State(self.R_g[idx], self.theta[idx], self.transl[idx], None, None)


class _Problem:
    """The IK energy of a set of frames for fixed betas (module docstring)."""

    def __init__(self, kin: _Kinematics, betas: torch.Tensor, config: IKConfig) -> None:
        self.kin, self.config = kin, config
        self.rest, self.tip_rest = kin.rest(betas)
        self.axes = joint_axes(self.rest)  # (15, 3, 3)
        c = config
        self.angle_weights = betas.new_tensor([c.pose_prior_weight, c.pose_prior_weight, c.twist_weight])
        self.rom_mid = torch.tensor(np.asarray(ROM_LIMITS), dtype=betas.dtype, device=betas.device).mean(-1)

    def evaluate(self, s: _State, target: torch.Tensor, w: torch.Tensor) -> _State:
        rotmats = torch.cat([s.R_g[:, None], axis_angle_to_rotmat(s.theta)], dim=1)
        kp, posed, G, moved = self.kin.pose(self.rest, self.tip_rest, rotmats)
        kp = kp + s.transl[:, None]
        data = (w * ((kp - target) ** 2).sum(-1)).sum(-1)
        angles = axis_angle_to_anatomical(s.theta, self.axes)
        reg = (self.angle_weights * angles**2).sum((-1, -2)) + self.config.rom_weight * (rom_violation(angles) ** 2).sum((-1, -2))
        return _State(s.R_g, s.theta, s.transl, data + reg, (kp, posed, G, moved))

    def step(self, s: _State, target: torch.Tensor, w: torch.Tensor, mu: torch.Tensor) -> torch.Tensor:
        """The damped Gauss-Newton step (B, 51) at an evaluated state.

        The normal equations are block-arrow: the 6 global unknowns (transl, global
        rotation) couple to every finger, fingers do not couple to each other; the 9x9
        finger blocks are eliminated first (Schur complement), then the 6x6 system solved.
        """
        kp, posed, G, moved = s.cache
        B = kp.shape[0]
        kin = self.kin
        sw = w.sqrt()
        fk = kin.finger_keypoints
        sw_f = sw[:, fk].repeat_interleave(3, dim=-1)  # (B, 5, 12)
        J = _finger_jacobians(kin, posed, G, moved, s.theta) * sw_f[..., None]  # (B, 5, 12, 15)
        r = (kp - target) * sw[..., None]
        r_f = r[:, fk].reshape(B, 5, 12)
        H = J.transpose(-1, -2) @ J  # (B, 5, 15, 15)
        g = (J.transpose(-1, -2) @ r_f[..., None])[..., 0]  # (B, 5, 15)
        # regularisers: linear in theta through the anatomical axes (3x3 blocks per joint)
        angles = axis_angle_to_anatomical(s.theta, self.axes)
        violation = rom_violation(angles)
        outside = (violation > 0).to(angles.dtype)
        signed = torch.where(angles > self.rom_mid, violation, -violation)
        lam = self.angle_weights + self.config.rom_weight * outside  # (B, 15, 3)
        g_reg = (self.axes @ (self.angle_weights * angles + self.config.rom_weight * signed)[..., None])[..., 0]
        H_reg = self.axes @ (lam[..., None] * self.axes.transpose(-1, -2))  # (B, 15, 3, 3)
        A_ff = H[:, :, 6:, 6:].clone(memory_format=torch.contiguous_format)
        A_ff.view(B, 5, 3, 3, 3, 3).diagonal(dim1=2, dim2=4)[...] += H_reg.view(B, 5, 3, 3, 3).permute(0, 1, 3, 4, 2)
        b_f = g[:, :, 6:] + g_reg.reshape(B, 5, 9)
        A_gf = H[:, :, :6, 6:]  # (B, 5, 6, 9)
        A_gg = H[:, :, :6, :6].sum(1)
        A_gg[:, :3, :3] += w[:, 0, None, None] * torch.eye(3, dtype=H.dtype, device=H.device)  # wrist keypoint
        b_g = g[:, :, :6].sum(1)
        b_g[:, :3] += sw[:, 0, None] * r[:, 0]
        # Levenberg-Marquardt damping on the diagonal
        d_ff, d_gg = A_ff.diagonal(dim1=-2, dim2=-1), A_gg.diagonal(dim1=-2, dim2=-1)
        scale = 1e-10 * torch.maximum(d_ff.amax((-1, -2)), d_gg.amax(-1)) + 1e-12  # (B,)
        d_ff += mu[:, None, None] * d_ff + scale[:, None, None]
        d_gg += mu[:, None] * d_gg + scale[:, None]
        L_f, info_f = torch.linalg.cholesky_ex(A_ff)
        X = torch.cholesky_solve(torch.cat([A_gf.transpose(-1, -2), b_f[..., None]], dim=-1), L_f)  # (B, 5, 9, 7)
        S = A_gg - (A_gf @ X[..., :6]).sum(1)
        rhs = b_g - (A_gf @ X[..., 6:]).sum(1)[..., 0]
        L_g, info_g = torch.linalg.cholesky_ex(S)
        delta_g = -torch.cholesky_solve(rhs[..., None], L_g)[..., 0]  # (B, 6)
        delta_f = -(X[..., 6] + (X[..., :6] @ delta_g[:, None, :, None])[..., 0])  # (B, 5, 9)
        delta = torch.cat([delta_g, delta_f.reshape(B, 45)], dim=-1)
        ok = (info_f == 0).all(-1) & (info_g == 0)
        return torch.where(ok[:, None], delta, torch.zeros_like(delta))

    @staticmethod
    def apply(s: _State, delta: torch.Tensor) -> _State:
        return _State(
            s.R_g @ axis_angle_to_rotmat(delta[:, 3:6]), s.theta + delta[:, 6:].reshape(-1, 15, 3), s.transl + delta[:, :3]
        )

    def solve(self, s: _State, target: torch.Tensor, w: torch.Tensor, iterations: int) -> tuple[_State, int]:
        """Levenberg-Marquardt, every frame with its own damping; returns the state and iterations run."""
        s = self.evaluate(s, target, w)
        mu = torch.full_like(s.cost, self.config.damping)
        done = 0
        for done in range(1, iterations + 1):
            delta = self.step(s, target, w, mu)
            trial = self.evaluate(self.apply(s, delta), target, w)
            better = trial.cost <= s.cost
            s = s.select(better, trial)
            mu = torch.where(better, mu / 3.0, mu * 4.0).clamp(1e-12, 1e6)
            if float(delta.abs().amax()) < self.config.step_tolerance:
                break
        return s, done


# --- initialisation ---------------------------------------------------------------------------


def _names_index(names: tuple[str, ...]) -> list[int]:
    return [MANO21_JOINT_NAMES.index(n) for n in names]


def _chain_descendants() -> list[list[int]]:
    """For each MANO joint 1-15, the MANO21 keypoints further along its finger, nearest first."""
    out = []
    for name in MANO_JOINT_NAMES[1:]:
        finger, k = name[:-1], int(name[-1])
        out.append([MANO21_JOINT_NAMES.index(f"{finger}{n}") for n in range(k + 1, 4)] + [MANO21_JOINT_NAMES.index(f"{finger}_tip")])
    return out


def _chain_children() -> list[int]:
    """For each MANO joint 1-15, the MANO21 keypoint its bone points to (next joint or the tip)."""
    return [chain[0] for chain in _chain_descendants()]


def _rotation_between(v: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """(..., 3) unit vectors -> (..., 3) axis-angle of the smallest rotation taking v onto u
    (zero where that is undefined: antiparallel or zero vectors)."""
    cross = torch.linalg.cross(v, u)
    s = torch.linalg.vector_norm(cross, dim=-1)
    c = (v * u).sum(-1)
    angle = torch.atan2(s, c)
    scale = torch.where(s > 1e-9, angle / torch.where(s > 1e-9, s, torch.ones_like(s)), torch.where(c > 0, 1.0, 0.0).to(s))
    return cross * scale[..., None]


def _analytic_init(problem: _Problem, target: torch.Tensor, w: torch.Tensor) -> _State:
    """Global pose from the palm by Umeyama, then each finger bone's smallest rotation."""
    kin = problem.kin
    rest_kp = torch.cat([problem.rest, problem.tip_rest], dim=-2)  # (21, 3); tips rest at their vertices
    palm = _names_index(PALM_JOINT_NAMES)
    B = target.shape[0]
    _, R_g, t_u = umeyama(rest_kp[palm].expand(B, -1, -1), target[:, palm], w[:, palm], with_scale=False)
    root = problem.rest[0]
    transl = t_u + (R_g @ root) - root
    G = [R_g] + [None] * (NUM_JOINTS - 1)
    pos = [root + transl] + [None] * (NUM_JOINTS - 1)  # model joint positions along the chains
    theta = target.new_zeros(B, 15, 3)
    for j, chain in zip(range(1, NUM_JOINTS), _chain_descendants()):
        parent = kin.parents[j]
        parent_G = G[parent]
        pos[j] = pos[parent] + (parent_G @ (rest_kp[j] - rest_kp[parent]))
        # aim the bone at the nearest observed keypoint further along the finger
        seen = w[:, chain] > 0  # (B, n)
        first = seen.to(torch.int64).argmax(-1)
        aim = torch.as_tensor(chain, device=target.device)[first]
        observed = target[torch.arange(B, device=target.device), aim] - pos[j]
        ok = seen.any(-1) & (torch.linalg.vector_norm(observed, dim=-1) > 1e-6)
        u = (parent_G.transpose(-1, -2) @ observed[..., None])[..., 0]
        u = u / torch.linalg.vector_norm(u, dim=-1, keepdim=True).clamp(min=1e-12)
        v = rest_kp[aim] - rest_kp[j]
        aa = _rotation_between(v / torch.linalg.vector_norm(v, dim=-1, keepdim=True), u)
        theta[:, j - 1] = torch.where(ok[:, None], aa, torch.zeros_like(aa))
        G[j] = parent_G @ axis_angle_to_rotmat(theta[:, j - 1])
    return _State(R_g, theta, transl)


# --- betas ----------------------------------------------------------------------------------------


def _length_pairs() -> tuple[list[int], list[int]]:
    """Pose-invariant keypoint pairs (MANO21): all pairs of rigid palm joints and every finger bone."""
    palm = _names_index(RIGID_PALM_NAMES)
    a = [palm[i] for i in range(len(palm)) for j in range(i + 1, len(palm))]
    b = [palm[j] for i in range(len(palm)) for j in range(i + 1, len(palm))]
    for j, child in zip(range(1, NUM_JOINTS), _chain_children()):
        a.append(j)
        b.append(child)
    return a, b


def _betas_from_lengths(kin: _Kinematics, target: torch.Tensor, w: torch.Tensor, config: IKConfig) -> torch.Tensor:
    """Betas whose rest distances match the data's mean bone lengths (Gauss-Newton, Gaussian prior)."""
    a, b = _length_pairs()
    pair_w = torch.minimum(w[:, a], w[:, b])  # (T, P)
    dist = torch.linalg.vector_norm(target[:, a] - target[:, b], dim=-1)
    total = pair_w.sum(0)
    observed = (pair_w * dist).sum(0) / total.clamp(min=1e-12)
    c = total / target.shape[0]  # mean weight per frame
    basis_j, basis_t = kin.shape_basis()
    rest0 = torch.cat(kin.rest(target.new_zeros(kin.num_betas)), dim=-2)  # (21, 3)
    basis = torch.cat([basis_j, basis_t], dim=-2).permute(1, 2, 0)  # (21, 3, K)
    betas = target.new_zeros(kin.num_betas)
    lam = config.betas_prior_weight
    eye = torch.eye(kin.num_betas, dtype=target.dtype, device=target.device)
    for _ in range(config.betas_length_iterations):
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


def _update_betas(
    problem: _Problem, states: list[_State], chunks: list[slice], target: torch.Tensor, w: torch.Tensor,
    betas: torch.Tensor, config: IKConfig,
) -> tuple[torch.Tensor, list[_State]]:
    """Exact least squares in (betas, per-frame translation) for fixed rotations."""
    kin = problem.kin
    basis_j, basis_t = kin.shape_basis()
    K = kin.num_betas
    H = config.betas_prior_weight * torch.eye(K, dtype=betas.dtype, device=betas.device)
    g = config.betas_prior_weight * betas
    T = target.shape[0]
    means = []
    for s, sl in zip(states, chunks):
        kp = s.cache[0]
        rotmats = torch.cat([s.R_g[:, None], axis_angle_to_rotmat(s.theta)], dim=1)
        Jb = kin.pose(basis_j, basis_t, rotmats[:, None], correctives=False)[0].permute(0, 2, 3, 1)  # (B, 21, 3, K)
        wc = w[sl]
        wsum = wc.sum(-1).clamp(min=1e-12)[:, None, None]
        r = kp - target[sl]
        r_mean = (wc[..., None] * r).sum(1, keepdim=True) / wsum
        J_mean = (wc[..., None, None] * Jb).sum(1, keepdim=True) / wsum[..., None]
        rc, Jc = r - r_mean, Jb - J_mean
        H = H + torch.einsum("bk,bkci,bkcj->ij", wc, Jc, Jc) / T
        g = g + torch.einsum("bk,bkci,bkc->i", wc, Jc, rc) / T
        means.append((r_mean[:, 0], J_mean[:, 0]))
    delta = -torch.linalg.solve(H, g)
    new_states = []
    for s, (r_mean, J_mean) in zip(states, means):
        transl = s.transl - r_mean - J_mean @ delta
        new_states.append(_State(s.R_g, s.theta, transl))
    return betas + delta, new_states


# --- public API --------------------------------------------------------------------------------


def _check_inputs(joints: torch.Tensor, joint_weights: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
    joints = torch.as_tensor(joints)
    check_shape(joints, ("T", NUM_KEYPOINTS, 3), "joints")
    if joints.shape[0] < 1:
        raise ValueError("joints: the sequence has no frames")
    dtype = torch.float64
    joints = joints.to(dtype)
    T = joints.shape[0]
    if joint_weights is None:
        w = torch.ones(T, NUM_KEYPOINTS, dtype=dtype, device=joints.device)
    else:
        w = torch.as_tensor(joint_weights).to(dtype=dtype, device=joints.device)
        if w.shape == (NUM_KEYPOINTS,):
            w = w.expand(T, NUM_KEYPOINTS)
        check_shape(w, (T, NUM_KEYPOINTS), "joint_weights")
        if not bool(torch.isfinite(w).all()) or bool((w < 0).any()):
            raise ValueError("joint_weights must be finite and >= 0 (0 = missing joint)")
    finite = torch.isfinite(joints).all(-1)
    if bool((~finite & (w > 0)).any()):
        raise ValueError("joints: NaN or inf at joints with positive weight; give them weight 0")
    joints = torch.where(finite[..., None], joints, torch.zeros_like(joints))
    return joints, w.clone()


def _right_model(model: Any) -> Any:
    side = getattr(model, "side", "right")
    if side not in SIDES:
        raise ValueError(f"model.side must be one of {SIDES}, got {side!r}")
    return model if side == "right" else mirror_hand_model(model)


def _fit_right(
    joints: torch.Tensor, w: torch.Tensor, model: Any, betas: torch.Tensor | None, config: IKConfig
) -> tuple[_State, torch.Tensor, torch.Tensor, int, dict[str, float]]:
    """IK on right-hand MANO21-ordered targets -> state (all frames, evaluated), betas, valid, iterations, timings."""
    timings: dict[str, float] = {}
    clock = time.perf_counter()
    kin = _Kinematics(model, joints.dtype, joints.device)
    target, w = joints[:, OPENPOSE_TO_MANO21], w[:, OPENPOSE_TO_MANO21]
    T = target.shape[0]
    valid = (w > 0).sum(-1) >= config.min_observed_joints
    if not bool(valid.any()):
        raise ValueError(
            f"no frame has {config.min_observed_joints} or more joints with positive weight; nothing to fit"
        )
    free_betas = betas is None
    if free_betas:
        betas = _betas_from_lengths(kin, target[valid], w[valid], config)
    else:
        betas = torch.as_tensor(betas).to(joints)
        check_shape(betas, (kin.num_betas,), "betas")
    timings["betas"] = time.perf_counter() - clock

    chunks = [slice(s, min(s + config.chunk_size, T)) for s in range(0, T, config.chunk_size)]
    problem = _Problem(kin, betas, config)
    tic = time.perf_counter()
    states = [_analytic_init(problem, target[sl], w[sl]) for sl in chunks]
    timings["init"] = time.perf_counter() - tic
    tic = time.perf_counter()
    iterations = 0

    def refine(states: list[_State], n: int) -> list[_State]:
        nonlocal iterations
        out, most = [], 0
        for s, sl in zip(states, chunks):
            s, k = problem.solve(s, target[sl], w[sl], n)
            out.append(s)
            most = max(most, k)
        iterations += most
        return out

    states = refine(states, config.init_iterations)
    if free_betas:
        for _ in range(config.betas_rounds):
            betas, states = _update_betas(problem, states, chunks, target, w, betas, config)
            problem = _Problem(kin, betas, config)
            states = refine(states, config.warm_iterations)
    state = _State(
        torch.cat([s.R_g for s in states]), torch.cat([s.theta for s in states]), torch.cat([s.transl for s in states]),
        torch.cat([s.cost for s in states]), tuple(torch.cat(parts) for parts in zip(*(s.cache for s in states))),
    )
    for _ in range(config.warm_sweeps if T > 1 else 0):
        prev_cost = state.cost[:-1]
        poor = torch.cat([torch.zeros(1, dtype=torch.bool, device=state.cost.device),
                          state.cost[1:] > config.restart_cost_ratio * prev_cost + config.restart_cost_floor_m2])
        poor &= valid
        if not bool(poor.any()):
            break
        idx = torch.nonzero(poor)[:, 0]
        candidate, k = problem.solve(state.index(idx - 1), target[idx], w[idx], config.warm_iterations)
        iterations += k
        current = _State(state.R_g[idx], state.theta[idx], state.transl[idx], state.cost[idx], tuple(c[idx] for c in state.cache))
        merged = current.select(candidate.cost < current.cost, candidate)
        log.debug("ik warm sweep: %d frames restarted, %d improved", len(idx), int((candidate.cost < current.cost).sum()))
        state.R_g[idx], state.theta[idx], state.transl[idx], state.cost[idx] = merged.R_g, merged.theta, merged.transl, merged.cost
        for full, part in zip(state.cache, merged.cache):
            full[idx] = part
    timings["solve"] = time.perf_counter() - tic
    return state, betas, valid, iterations, timings


def fit_ik(
    joints: torch.Tensor,
    model: Any,
    joint_weights: torch.Tensor | None = None,
    betas: torch.Tensor | None = None,
    fps: float = 30.0,
    side: str = "right",
    config: IKConfig = IKConfig(),
) -> IKResult:
    """Fit hand parameters to 3D joints.

    Args:
        joints: (T, 21, 3) metres, OpenPose order, of a ``side`` hand.
        model: a HandModel (either side: the fit runs on its right-hand version; the
            returned motion poses the ``side`` version).
        joint_weights: (21,) or (T, 21) >= 0, 0 for missing joints (default all 1).
        betas: (K,) fixed shape, or None to fit one shape for the sequence.
        fps: frame rate of ``joints`` (stored in the motion).
        side: "right" or "left"; left joints are mirrored in and the result mirrored out.
        config: solver settings and energy weights.

    Returns:
        IKResult; ``motion.valid`` is False on frames with fewer than
        ``config.min_observed_joints`` weighted joints, which are filled by SLERP/linear
        interpolation from their neighbours. Computation is float64; the motion is float64.
    """
    tic = time.perf_counter()
    if side not in SIDES:
        raise ValueError(f"side must be one of {SIDES}, got {side!r}")
    joints, w = _check_inputs(joints, joint_weights)
    right = mirror_points(joints) if side == "left" else joints
    state, betas, valid, iterations, timings = _fit_right(right, w, _right_model(model), betas, config)
    keypoints = state.cache[0][:, MANO21_TO_OPENPOSE]
    residual = torch.linalg.vector_norm(keypoints - right, dim=-1)
    orient = rotmat_to_axis_angle(state.R_g)
    pose, transl = state.theta, state.transl
    if not bool(valid.all()):
        orient, pose, transl = fill_gaps_axis_angle(orient, valid), fill_gaps_axis_angle(pose, valid), fill_gaps_linear(transl, valid)
    motion = HandMotion(
        global_orient=orient, transl=transl, hand_pose=pose, betas=betas, fps=fps, side="right", valid=valid,
        meta={"source": "fit_ik", "ik_config": dataclasses.asdict(config)},
    )
    if side == "left":
        motion = motion.mirrored()
    timings["total"] = time.perf_counter() - tic
    log.info("fit_ik: %d frames in %.3f s (%.0f frames/s), mean residual %.2f mm",
             len(motion), timings["total"], len(motion) / timings["total"], 1e3 * float(residual[w > 0].mean()) if bool((w > 0).any()) else 0.0)
    return IKResult(motion=motion, residual_m=residual, iterations=iterations, timings_s=timings)


def translation_from_keypoints2d(
    points_local: torch.Tensor, keypoints2d_px: torch.Tensor, K: torch.Tensor, weights: torch.Tensor, refine: int = 1
) -> tuple[torch.Tensor, torch.Tensor]:
    """Camera-frame translation that projects posed joints onto 2D keypoints, in closed form.

    With ``P = points_local + t`` and ``K = [[fx, s, cx], [0, fy, cy], [0, 0, 1]]`` the
    projection equations are linear in t:
    ``fx tx + s ty - (u - cx) tz = (u - cx) Z - fx X - s Y`` and
    ``fy ty - (v - cy) tz = (v - cy) Z - fy Y``; weighted least squares per frame,
    re-weighted ``refine`` times by 1 / depth^2 so the residual approximates pixels.

    Args:
        points_local: (T, N, 3) metres, the posed joints in camera axes without translation.
        keypoints2d_px: (T, N, 2) pixels; K: (3, 3); weights: (T, N) >= 0 (confidence).

    Returns:
        transl (T, 3) metres and ok (T,) bool: at least two weighted keypoints and the
        hand in front of the camera.
    """
    check_shape(points_local, ("T", "N", 3), "points_local")
    T, N = points_local.shape[:2]
    check_shape(keypoints2d_px, (T, N, 2), "keypoints2d_px")
    check_shape(weights, (T, N), "weights")
    check_intrinsics(K)
    K = K.to(points_local)
    fx, s, cx, fy, cy = K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2]
    X, Y, Z = points_local.unbind(-1)
    du, dv = keypoints2d_px[..., 0].to(Z) - cx, keypoints2d_px[..., 1].to(Z) - cy
    zero, one = torch.zeros_like(Z), torch.ones_like(Z)
    A = torch.stack([torch.stack([fx * one, s * one, -du], -1), torch.stack([zero, fy * one, -dv], -1)], -2)  # (T, N, 2, 3)
    b = torch.stack([du * Z - fx * X - s * Y, dv * Z - fy * Y], -1)  # (T, N, 2)
    w = weights.to(Z).clamp(min=0)
    ok = (w > 0).sum(-1) >= 2
    row_w = w
    transl = points_local.new_zeros(T, 3)
    for _ in range(1 + refine):
        H = torch.einsum("tn,tnri,tnrj->tij", row_w, A, A)
        g = torch.einsum("tn,tnri,tnr->ti", row_w, A, b)
        ridge = 1e-12 * H.diagonal(dim1=-2, dim2=-1).amax(-1).clamp(min=1e-12)
        transl = torch.linalg.solve(H + ridge[:, None, None] * torch.eye(3, dtype=H.dtype, device=H.device), g)
        depth = (Z + transl[:, 2:3]).clamp(min=1e-3)
        row_w = w / depth**2
    ok &= (Z + transl[:, 2:3]).amin(-1) > 0
    return transl, ok


def ik_from_landmarks(
    landmarks3d: torch.Tensor,
    keypoints2d_px: torch.Tensor,
    K: torch.Tensor,
    confidence: torch.Tensor,
    model: Any,
    present: torch.Tensor,
    fps: float = 30.0,
    side: str = "right",
    betas: torch.Tensor | None = None,
    config: IKConfig = IKConfig(),
) -> HandMotion:
    """Per-frame hand parameters in the camera frame from a detector's metric landmarks.

    Args:
        landmarks3d: (T, 21, 3) hand-centred metric landmarks (metres, camera axes, any
            origin per frame: the fit's translation absorbs it), OpenPose order.
        keypoints2d_px: (T, 21, 2) pixels; K: (3, 3) intrinsics; confidence: (T, 21) in [0, 1].
        model: a HandModel (see ``fit_ik``); present: (T,) bool, frames with a detection.
        fps, side, betas, config: as in ``fit_ik``.

    Returns:
        HandMotion in the camera frame: orientation, pose and betas from IK on the
        landmarks (weights = confidence), translation per frame from the 2D keypoints
        (``translation_from_keypoints2d``). ``valid`` is False where the frame is not
        present, has too few confident joints or no translation solution; those frames
        hold values interpolated from their neighbours. ``confidence`` is the mean keypoint
        confidence of the frame.
    """
    landmarks3d = torch.as_tensor(landmarks3d).to(torch.float64)
    check_shape(landmarks3d, ("T", NUM_KEYPOINTS, 3), "landmarks3d")
    T = landmarks3d.shape[0]
    keypoints2d_px = torch.as_tensor(keypoints2d_px).to(torch.float64)
    check_shape(keypoints2d_px, (T, NUM_KEYPOINTS, 2), "keypoints2d_px")
    confidence = torch.as_tensor(confidence).to(torch.float64)
    check_shape(confidence, (T, NUM_KEYPOINTS), "confidence")
    present = torch.as_tensor(present).bool()
    check_shape(present, (T,), "present")
    K = torch.as_tensor(K).to(torch.float64)
    check_intrinsics(K)
    weights = confidence.clamp(min=0) * present[:, None]
    fit = fit_ik(landmarks3d, model, weights, betas=betas, fps=fps, side=side, config=config)
    motion = fit.motion
    # joints of the fitted hand without translation, in the side's own frame
    joints_local = _joints_without_translation(motion, model)
    transl, ok = translation_from_keypoints2d(joints_local, keypoints2d_px, K, weights)
    valid = motion.valid & present & ok
    if bool(valid.any()) and not bool(valid.all()):
        transl = fill_gaps_linear(transl, valid)
        motion = motion.replace(
            global_orient=fill_gaps_axis_angle(motion.global_orient, valid), hand_pose=fill_gaps_axis_angle(motion.hand_pose, valid)
        )
    frame_conf = (confidence * present[:, None]).mean(-1)
    return motion.replace(transl=transl, valid=valid, confidence=frame_conf, meta={**motion.meta, "source": "ik_from_landmarks"})


def _joints_without_translation(motion: HandMotion, model: Any) -> torch.Tensor:
    """(T, 21, 3) joints of ``motion`` posed by the ``motion.side`` version of ``model`` with zero translation."""
    side_model = model if getattr(model, "side", "right") == motion.side else mirror_hand_model(model)
    return motion.replace(transl=torch.zeros_like(motion.transl)).joints(side_model)
