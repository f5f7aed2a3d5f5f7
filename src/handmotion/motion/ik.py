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
   (``warm_sweeps`` sweeps); with ``warm_from_neighbours``, from the nearest valid frames
   either side (the initialisation from a detector's landmarks restarts every frame so,
   fit/init.py ``landmark_ik_config``).

Layout: this module is the solver; the kinematic model and its Jacobians are
motion/ik_kinematics.py, step 1 is motion/ik_shape.py. The video pipeline's use of it
(IK on a detector's landmarks, translation from the 2D keypoints) is fit/init.py.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from typing import Any

import numpy as np
import torch

from handmotion.constants import PRIOR_FPS, SIDES
from handmotion.geometry.align import umeyama
from handmotion.geometry.checks import check_shape
from handmotion.geometry.interpolate import fill_gaps_axis_angle, fill_gaps_linear
from handmotion.geometry.rotations import axis_angle_to_rotmat, rotmat_to_axis_angle
from handmotion.hand.anatomy import ROM_LIMITS, axis_angle_to_anatomical, joint_axes, rom_violation
from handmotion.hand.joints import MANO21_TO_OPENPOSE, NUM_KEYPOINTS, NUM_MANO_JOINTS, OPENPOSE_TO_MANO21
from handmotion.hand.mirror import mirror_hand_model, mirror_points
from handmotion.motion.ik_kinematics import Kinematics, chain_descendants, finger_jacobians, keypoint_indices, rotation_between
from handmotion.motion.ik_shape import betas_from_lengths
from handmotion.motion.motion import HandMotion

log = logging.getLogger(__name__)

NUM_FRAME_PARAMS = 3 + 3 + 45  # transl, global rotation increment, hand_pose
#: The rigid palm joints used for the analytic global orientation (the thumb CMC moves in real hands).
PALM_JOINT_NAMES = ("wrist", "index1", "middle1", "ring1", "pinky1")


@dataclasses.dataclass(frozen=True)
class IKConfig:
    """Inverse-kinematics settings. Energies are per frame in m^2 (data) and rad^2 (angles)."""

    init_iterations: int = 6  # LM iterations from the analytic start (every frame)
    warm_iterations: int = 3  # LM iterations of every warm-started pass (after a betas update, restarts)
    betas_rounds: int = 1  # alternations betas/translation update <-> pose refinement (free betas only)
    warm_sweeps: int = 2  # temporal sweeps restarting poor frames from their predecessor
    restart_cost_ratio: float = 4.0  # a frame is restarted when its cost exceeds this times its predecessor's ...
    restart_cost_floor_m2: float = 1e-6  # ... plus this (m^2)
    # restart from the nearest valid frames either side (False: from the predecessor only)
    warm_from_neighbours: bool = False
    damping: float = 1e-4  # initial LM damping, relative to the diagonal of J^T J
    step_tolerance: float = 1e-9  # stop a pass when no frame's step exceeds this (m or rad)
    rom_weight: float = 1e-2  # per rad^2 outside the active range of motion (anatomy.rom_violation)
    pose_prior_weight: float = 1e-7  # per rad^2 of flexion and abduction (towards the flat hand)
    twist_weight: float = 1e-6  # per rad^2 of twist about the bone (unobservable for distal joints)
    betas_prior_weight: float = 1e-6  # per unit^2 of betas (standard normal shape prior)
    betas_length_iterations: int = 10  # Gauss-Newton iterations of the bone-length betas fit
    # the bone-length fit matches distances corrected for the joints' noise (motion/ik_shape.py);
    # False: their mean over frames, which noise lengthens
    betas_length_debias: bool = False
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

    def __init__(self, kin: Kinematics, betas: torch.Tensor, config: IKConfig) -> None:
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
        J = finger_jacobians(kin, posed, G, moved, s.theta) * sw_f[..., None]  # (B, 5, 12, 15)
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


def _analytic_init(problem: _Problem, target: torch.Tensor, w: torch.Tensor) -> _State:
    """Global pose from the palm by Umeyama, then each finger bone's smallest rotation."""
    kin = problem.kin
    rest_kp = torch.cat([problem.rest, problem.tip_rest], dim=-2)  # (21, 3); tips rest at their vertices
    palm = keypoint_indices(PALM_JOINT_NAMES)
    B = target.shape[0]
    _, R_g, t_u = umeyama(rest_kp[palm].expand(B, -1, -1), target[:, palm], w[:, palm], with_scale=False)
    root = problem.rest[0]
    transl = t_u + (R_g @ root) - root
    G = [R_g] + [None] * (NUM_MANO_JOINTS - 1)
    pos = [root + transl] + [None] * (NUM_MANO_JOINTS - 1)  # model joint positions along the chains
    theta = target.new_zeros(B, 15, 3)
    for j, chain in zip(range(1, NUM_MANO_JOINTS), chain_descendants()):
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
        aa = rotation_between(v / torch.linalg.vector_norm(v, dim=-1, keepdim=True), u)
        theta[:, j - 1] = torch.where(ok[:, None], aa, torch.zeros_like(aa))
        G[j] = parent_G @ axis_angle_to_rotmat(theta[:, j - 1])
    return _State(R_g, theta, transl)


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


def _warm_pairs(valid: torch.Tensor, neighbours: bool) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """(frames, sources) index pairs of one warm sweep, each an (N,) int64 tensor of frame
    indices into ``valid`` (T,) bool: each valid frame t > 0 and its predecessor t - 1;
    with ``neighbours``, two pairs: each valid frame and the nearest valid frame before it,
    then each valid frame and the nearest valid frame after it."""
    if not neighbours:
        frames = torch.nonzero(valid[1:])[:, 0] + 1
        return [(frames, frames - 1)]
    idx = torch.nonzero(valid)[:, 0]
    return [(idx[1:], idx[:-1]), (idx[:-1], idx[1:])]


def _fit_right(
    joints: torch.Tensor, w: torch.Tensor, model: Any, betas: torch.Tensor | None, config: IKConfig
) -> tuple[_State, torch.Tensor, torch.Tensor, int, dict[str, float]]:
    """IK on right-hand MANO21-ordered targets -> state (all frames, evaluated), betas, valid, iterations, timings."""
    timings: dict[str, float] = {}
    clock = time.perf_counter()
    kin = Kinematics(model, joints.dtype, joints.device)
    target, w = joints[:, OPENPOSE_TO_MANO21], w[:, OPENPOSE_TO_MANO21]
    T = target.shape[0]
    valid = (w > 0).sum(-1) >= config.min_observed_joints
    if not bool(valid.any()):
        raise ValueError(
            f"no frame has {config.min_observed_joints} or more joints with positive weight; nothing to fit"
        )
    free_betas = betas is None
    if free_betas:
        betas = betas_from_lengths(kin, target[valid], w[valid], config.betas_prior_weight, config.betas_length_iterations,
                                   config.betas_length_debias)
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
    pairs = _warm_pairs(valid, config.warm_from_neighbours)
    # With the neighbours' sweeps a frame is restarted from a source only when the source's
    # solution changed since this direction last tried it: the same start gives the same
    # candidate, which the frame's cost (never higher since) would refuse again.
    tried = [torch.zeros(T, dtype=torch.bool, device=valid.device) for _ in pairs] if config.warm_from_neighbours else None
    for _ in range(config.warm_sweeps if T > 1 else 0):
        restarted = False
        for d, (frames, sources) in enumerate(pairs):
            poor = state.cost[frames] > config.restart_cost_ratio * state.cost[sources] + config.restart_cost_floor_m2
            if tried is not None:
                poor &= ~tried[d][sources]
                tried[d][:] = True
            if not bool(poor.any()):
                continue
            idx, src = frames[poor], sources[poor]
            candidate, k = problem.solve(state.index(src), target[idx], w[idx], config.warm_iterations)
            iterations += k
            restarted = True
            current = _State(state.R_g[idx], state.theta[idx], state.transl[idx], state.cost[idx], tuple(c[idx] for c in state.cache))
            better = candidate.cost < current.cost
            merged = current.select(better, candidate)
            log.debug("ik warm sweep: %d frames restarted, %d improved", len(idx), int(better.sum()))
            state.R_g[idx], state.theta[idx], state.transl[idx], state.cost[idx] = merged.R_g, merged.theta, merged.transl, merged.cost
            for full, part in zip(state.cache, merged.cache):
                full[idx] = part
            if tried is not None:
                for mask in tried:
                    mask[idx[better]] = False
        if not restarted:
            break
    timings["solve"] = time.perf_counter() - tic
    return state, betas, valid, iterations, timings


def fit_ik(
    joints: torch.Tensor,
    model: Any,
    joint_weights: torch.Tensor | None = None,
    betas: torch.Tensor | None = None,
    fps: float = PRIOR_FPS,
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
