"""Inverse kinematics (handmotion.motion.ik): synthetic round trips on the built-in openhand model."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from handmotion.geometry.camera import project_points
from handmotion.geometry.rotations import axis_angle_to_rotmat
from handmotion.hand import load_hand_model, mirror_hand_model, mirror_points
from handmotion.hand.anatomy import ROM_LIMITS, anatomical_to_axis_angle, axis_angle_to_anatomical, joint_axes
from handmotion.hand.joints import MANO21_TO_OPENPOSE
from handmotion.hand.joints import OPENPOSE_JOINT_NAMES
from handmotion.motion import ik_kinematics
from handmotion.fit.init import ik_from_landmarks
from handmotion.geometry.camera import translation_from_keypoints2d
from handmotion.motion.ik import IKConfig, fit_ik
from handmotion.motion.ik_kinematics import right_jacobian_so3
from handmotion.motion.ik_shape import observed_distances

F64 = torch.float64
FINGER_BONES = [(OPENPOSE_JOINT_NAMES.index(a), OPENPOSE_JOINT_NAMES.index(b)) for a, b in [
    (f"{f}{k}", f"{f}{k + 1}" if k < 3 else f"{f}_tip") for f in ("thumb", "index", "middle", "ring", "pinky") for k in (1, 2, 3)
]]


@pytest.fixture(scope="module")
def model():
    return load_hand_model("openhand", "right")


def random_params(model, T: int, seed: int, betas: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
    """Plausible parameters: anatomical angles uniform in 70% of the active range, random orientation."""
    g = torch.Generator().manual_seed(seed)
    betas = torch.randn(10, generator=g, dtype=F64) if betas is None else betas
    axes = joint_axes(model.rest_joints(betas))
    lim = torch.as_tensor(np.array(ROM_LIMITS))
    angles = 0.7 * (lim[..., 0] + torch.rand(T, 15, 3, generator=g, dtype=F64) * (lim[..., 1] - lim[..., 0]))
    return dict(
        global_orient=torch.randn(T, 3, generator=g, dtype=F64),
        hand_pose=anatomical_to_axis_angle(angles, axes),
        betas=betas,
        transl=0.1 * torch.randn(T, 3, generator=g, dtype=F64),
        angles=angles,
        axes=axes,
    )


def posed_joints(model, p: dict[str, torch.Tensor]) -> torch.Tensor:
    T = p["global_orient"].shape[0]
    return model.joints_only(p["global_orient"], p["hand_pose"], p["betas"].expand(T, -1), p["transl"])


def bone_lengths(joints: torch.Tensor) -> torch.Tensor:
    return torch.stack([(joints[..., b, :] - joints[..., a, :]).norm(dim=-1) for a, b in FINGER_BONES], -1)


def test_right_jacobian_so3_matches_finite_differences():
    torch.manual_seed(0)
    for theta in (torch.randn(3, dtype=F64), torch.tensor([1e-5, -2e-5, 0.0], dtype=F64), torch.zeros(3, dtype=F64)):
        d = 1e-6 * torch.randn(3, dtype=F64)
        lhs = axis_angle_to_rotmat(theta + d)
        rhs = axis_angle_to_rotmat(theta) @ axis_angle_to_rotmat(right_jacobian_so3(theta) @ d)
        assert torch.allclose(lhs, rhs, atol=1e-11)


def test_keypoint_jacobian_matches_autograd(model):
    p = random_params(model, 2, seed=1)
    kin = ik_kinematics.Kinematics(model, F64, torch.device("cpu"))
    rest, tip_rest = kin.rest(p["betas"])
    R_g = axis_angle_to_rotmat(p["global_orient"])
    rotmats = torch.cat([R_g[:, None], axis_angle_to_rotmat(p["hand_pose"])], 1)
    kp, posed, G, moved = kin.pose(rest, tip_rest, rotmats)
    J = ik_kinematics.finger_jacobians(kin, posed, G, moved, p["hand_pose"])  # (2, 5, 12, 15)
    for b in range(2):
        def f(x: torch.Tensor, b: int = b) -> torch.Tensor:
            rot = torch.cat([(R_g[b] @ axis_angle_to_rotmat(x[3:6]))[None], axis_angle_to_rotmat(x[6:].view(15, 3))])
            return (kin.pose(rest, tip_rest, rot)[0] + x[:3]).reshape(-1)

        x0 = torch.cat([torch.zeros(6, dtype=F64), p["hand_pose"][b].reshape(-1)])
        full = torch.autograd.functional.jacobian(f, x0)  # (63, 51)
        for finger in range(5):
            rows = (3 * kin.finger_keypoints[finger][:, None] + torch.arange(3)).reshape(-1)
            cols = torch.cat([torch.arange(6), 6 + 9 * finger + torch.arange(9)])
            assert torch.allclose(full[rows][:, cols], J[b, finger], atol=1e-12)
            others = torch.ones(51, dtype=torch.bool)
            others[cols] = False
            assert float(full[rows][:, others].abs().max()) == 0.0  # fingers do not couple
    # the kinematics helper reproduces the model's own fast path
    expected = model.joints_only(p["global_orient"], p["hand_pose"], p["betas"].expand(2, -1))
    assert torch.allclose(kp[:, MANO21_TO_OPENPOSE], expected, atol=1e-12)


def test_round_trip_recovers_joints_and_parameters(model):
    p = random_params(model, 12, seed=2)
    joints = posed_joints(model, p)
    result = fit_ik(joints, model, fps=30.0)
    assert result.residual_m.shape == (12, 21)
    assert float(result.residual_m.mean()) < 5e-4  # brief: <= 1 mm (the default betas prior costs ~0.2 mm)
    assert float(result.residual_m.max()) < 2e-3
    refit = result.motion.joints(model)
    assert torch.allclose(refit, joints, atol=2e-3)
    # identifiable parameters: flexion of every joint, global orientation, translation
    angles = axis_angle_to_anatomical(result.motion.hand_pose, p["axes"])
    assert float((angles[..., 0] - p["angles"][..., 0]).abs().max()) < np.deg2rad(8.0)
    assert float((angles[:, :12, 0] - p["angles"][:, :12, 0]).abs().mean()) < np.deg2rad(1.0)
    R_err = axis_angle_to_rotmat(result.motion.global_orient).transpose(-1, -2) @ axis_angle_to_rotmat(p["global_orient"])
    assert float(torch.linalg.matrix_norm(R_err - torch.eye(3, dtype=F64)).max()) < 0.02
    assert torch.allclose(result.motion.transl, p["transl"], atol=2e-3)
    assert result.motion.valid.all() and result.motion.side == "right" and result.motion.fps == 30.0
    assert result.iterations > 0 and result.timings_s["total"] > 0 and result.frames_per_second > 0


def test_betas_recovery_matches_bone_lengths(model):
    p = random_params(model, 10, seed=3)
    joints = posed_joints(model, p)
    result = fit_ik(joints, model, config=IKConfig(betas_prior_weight=1e-9))  # near-flat prior: data decides
    true_rest = model.joints_only(torch.zeros(3, dtype=F64), torch.zeros(15, 3, dtype=F64), p["betas"])
    fit_rest = model.joints_only(torch.zeros(3, dtype=F64), torch.zeros(15, 3, dtype=F64), result.motion.betas)
    assert float((bone_lengths(true_rest) - bone_lengths(fit_rest)).abs().max()) < 3e-4
    # the dominant shape factor (overall size) is recovered outright
    assert abs(float(result.motion.betas[0] - p["betas"][0])) < 0.05
    # fixed betas are kept as given
    fixed = fit_ik(joints, model, betas=p["betas"])
    assert torch.equal(fixed.motion.betas, p["betas"])
    assert float(fixed.residual_m.mean()) < 1e-4


def test_noise_corrected_bone_lengths(model):
    """Isotropic joint noise lengthens the mean observed distance by about 2 s^2 / d; the
    noise-corrected distance (motion/ik_shape.py) removes that, and the shape fitted
    to it (bone lengths only, ``betas_rounds=0``) is closer to the true one."""
    d, s = 0.03, 0.008  # a 30 mm bone, 8 mm noise per axis on each end
    g = torch.Generator().manual_seed(0)
    ends = torch.tensor([0.0, 0.0, 0.0], dtype=F64), torch.tensor([d, 0.0, 0.0], dtype=F64)
    n = 20000
    dist = ((ends[1] + s * torch.randn(n, 3, generator=g, dtype=F64))
            - (ends[0] + s * torch.randn(n, 3, generator=g, dtype=F64))).norm(dim=-1)[:, None]
    w = torch.ones_like(dist)
    plain = float(observed_distances(dist, w, debias_noise=False))
    fixed = float(observed_distances(dist, w, debias_noise=True))
    assert plain - d > 0.8 * 2 * s**2 / d  # the mean is lengthened (about 4 mm here)
    assert abs(fixed - d) < 0.25 * (plain - d)

    p = random_params(model, 200, seed=5)
    joints = posed_joints(model, p)
    noisy = joints + 0.008 * torch.randn(joints.shape, generator=g, dtype=F64)
    rest = lambda betas: bone_lengths(model.joints_only(torch.zeros(3, dtype=F64), torch.zeros(15, 3, dtype=F64), betas))  # noqa: E731
    errors = {}
    for debias in (False, True):
        config = IKConfig(betas_prior_weight=1e-9, betas_rounds=0, betas_length_debias=debias)
        errors[debias] = float((rest(fit_ik(noisy, model, config=config).motion.betas) - rest(p["betas"])).abs().mean())
    assert errors[True] < 0.5 * errors[False]


def test_masked_joints_are_ignored(model):
    p = random_params(model, 6, seed=4)
    joints = posed_joints(model, p)
    corrupted = joints.clone()
    masked = [OPENPOSE_JOINT_NAMES.index(n) for n in ("wrist", "index_tip", "ring3")]
    corrupted[:, masked] += 0.05
    corrupted[:, OPENPOSE_JOINT_NAMES.index("pinky_tip")] = float("nan")
    masked.append(OPENPOSE_JOINT_NAMES.index("pinky_tip"))
    weights = torch.ones(21, dtype=F64)
    weights[masked] = 0.0
    result = fit_ik(corrupted, model, weights, betas=p["betas"])
    keep = weights > 0
    assert float(result.residual_m[:, keep].mean()) < 2e-4
    # the masked joints follow the model, not the corrupted targets (which are 50 mm off)
    refit = result.motion.joints(model)
    assert float((refit - joints).norm(dim=-1)[:, masked].max()) < 0.02


def test_per_frame_weights_and_unobserved_frames(model):
    p = random_params(model, 8, seed=5)
    joints = posed_joints(model, p)
    weights = torch.ones(8, 21, dtype=F64)
    corrupted = joints.clone()
    corrupted[2, 8] += 0.03  # index tip of frame 2 only
    weights[2, 8] = 0.0
    corrupted[5] = 0.0  # frame 5 not observed at all
    weights[5] = 0.0
    result = fit_ik(corrupted, model, weights, betas=p["betas"])
    assert result.motion.valid.tolist() == [True] * 5 + [False] + [True] * 2
    assert float(result.residual_m[2, 8]) > 0.02 and float(result.residual_m[2, :8].max()) < 1e-3
    # the unobserved frame is interpolated from its neighbours (finite, between them)
    assert torch.isfinite(result.motion.hand_pose[5]).all()
    assert float((result.motion.transl[5] - 0.5 * (p["transl"][4] + p["transl"][6])).abs().max()) < 1e-3


def test_neighbours_warm_sweeps_recover_frames_whose_palm_is_missing(model):
    """Frames 3-5 of a slowly turning hand lose the wrist and the four finger MCPs (a
    detector's zero-confidence keypoints): the analytic start has no palm joint to align
    and puts the hand in its rest orientation at the origin, and the frame's own
    Levenberg-Marquardt stays in the minimum it reaches from there (the IK's own warm
    starts restart a frame only from its predecessor, and only above 4x its energy).
    Restarting every frame from its neighbours' solutions (``landmark_ik_config(None,
    sweeps)``) finds the hand. With two palm joints left instead, whether the frame's own
    start lands far off depends on the last bits of floating point (over 20 mm on one
    machine, 10 mm on another); with none, 12 of 12 seeds land 23-159 mm off."""
    from handmotion.fit.init import landmark_ik_config
    from handmotion.geometry.rotations import rotmat_to_axis_angle

    T, g = 9, torch.Generator().manual_seed(101)
    p = random_params(model, 1, seed=1)
    axis = torch.randn(3, generator=g, dtype=F64)
    turn = torch.stack([axis_angle_to_rotmat(axis / axis.norm() * 0.05 * t) for t in range(T)])  # 2.9 deg per frame
    q = dict(p, global_orient=rotmat_to_axis_angle(turn @ axis_angle_to_rotmat(p["global_orient"][0])),
             hand_pose=p["hand_pose"].expand(T, -1, -1), transl=p["transl"].expand(T, -1))
    joints = posed_joints(model, q)
    noisy = joints + 0.002 * torch.randn(joints.shape, generator=g, dtype=F64)
    weights = torch.ones(T, 21, dtype=F64)
    weights[3:6, [OPENPOSE_JOINT_NAMES.index(n) for n in ("wrist", "index1", "middle1", "ring1", "pinky1")]] = 0.0
    errors, results = {}, {}
    for name, config in (("own", IKConfig()), ("neighbours", landmark_ik_config(None, 6))):
        results[name] = fit_ik(noisy, model, weights, betas=p["betas"], config=config)
        errors[name] = 1000 * (results[name].motion.joints(model) - joints).norm(dim=-1).mean(-1)  # (T,) mm, every joint
    assert errors["own"][3:6].max() > 20.0  # a frame turned away from the hand
    assert errors["neighbours"][3:6].max() < 7.0
    assert errors["neighbours"].max() < 7.0 and errors["neighbours"].mean() <= errors["own"].mean()
    # a source unchanged since its direction last tried it is not tried again: once nothing
    # improves, the sweeps stop before all 6 x 2 passes have run
    config = landmark_ik_config(None, 6)
    assert results["neighbours"].iterations < config.init_iterations + 6 * 2 * config.warm_iterations


def test_left_hand_round_trip(model):
    left_model = mirror_hand_model(model)
    p = random_params(model, 6, seed=6)
    right = posed_joints(model, p)
    left = mirror_points(right)
    for given in (model, left_model):
        result = fit_ik(left, given, side="left")
        assert result.motion.side == "left"
        assert float(result.residual_m.mean()) < 5e-4
        assert torch.allclose(result.motion.joints(left_model), left, atol=2e-3)


def test_ik_from_landmarks_recovers_camera_translation(model):
    p = random_params(model, 5, seed=7)
    p["transl"] = torch.tensor([0.05, -0.03, 0.45], dtype=F64) + 0.05 * torch.randn(5, 3, dtype=F64, generator=torch.Generator().manual_seed(0))
    p["global_orient"] = 0.3 * p["global_orient"]
    joints_cam = posed_joints(model, p)
    K = torch.tensor([[900.0, 0.0, 640.0], [0.0, 900.0, 360.0], [0.0, 0.0, 1.0]], dtype=F64)
    keypoints2d = project_points(joints_cam, K)
    landmarks = joints_cam - joints_cam.mean(1, keepdim=True)  # hand-centred, metric
    confidence = torch.ones(5, 21, dtype=F64)
    present = torch.tensor([True, True, False, True, True])
    motion = ik_from_landmarks(landmarks, keypoints2d, K, confidence, model, present, fps=25.0, betas=p["betas"])
    assert motion.valid.tolist() == [True, True, False, True, True] and motion.fps == 25.0
    err = (motion.transl - p["transl"]).norm(dim=-1)
    assert float(err[present].max()) < 1e-3
    assert torch.allclose(project_points(motion.joints(model)[present], K), keypoints2d[present], atol=0.5)
    assert motion.frame_confidence.tolist() == [1.0, 1.0, 0.0, 1.0, 1.0]


def test_translation_from_keypoints2d_exact_with_skew():
    g = torch.Generator().manual_seed(8)
    points = 0.05 * torch.randn(4, 21, 3, generator=g, dtype=F64)
    t = torch.tensor([[0.1, -0.05, 0.6]], dtype=F64) + 0.05 * torch.randn(4, 3, generator=g, dtype=F64)
    K = torch.tensor([[800.0, 2.0, 320.0], [0.0, 780.0, 240.0], [0.0, 0.0, 1.0]], dtype=F64)
    uv = project_points(points + t[:, None], K)
    weights = torch.rand(4, 21, generator=g, dtype=F64)
    weights[3] = 0.0
    weights[3, 0] = 1.0  # one keypoint: no solution
    transl, ok = translation_from_keypoints2d(points, uv, K, weights)
    assert ok.tolist() == [True, True, True, False]
    assert torch.allclose(transl[:3], t[:3], atol=1e-9)


def test_bad_inputs_raise(model):
    joints = torch.zeros(4, 21, 3, dtype=F64)
    with pytest.raises(ValueError, match="joints"):
        fit_ik(torch.zeros(4, 20, 3), model)
    with pytest.raises(ValueError, match="joint_weights"):
        fit_ik(joints, model, torch.ones(4, 20))
    with pytest.raises(ValueError, match="joint_weights"):
        fit_ik(joints, model, -torch.ones(21))
    with pytest.raises(ValueError, match="betas"):
        fit_ik(joints, model, betas=torch.zeros(9))
    with pytest.raises(ValueError, match="side"):
        fit_ik(joints, model, side="both")
    with pytest.raises(ValueError, match="no frame"):
        fit_ik(joints, model, torch.zeros(21))
    with pytest.raises(ValueError, match="NaN"):
        fit_ik(torch.full((4, 21, 3), float("nan")), model)
    K = torch.eye(3, dtype=F64)
    with pytest.raises(ValueError, match="keypoints2d_px"):
        ik_from_landmarks(joints, torch.zeros(3, 21, 2), K, torch.ones(4, 21), model, torch.ones(4, dtype=torch.bool))
    with pytest.raises(ValueError, match="present"):
        ik_from_landmarks(joints, torch.zeros(4, 21, 2), K, torch.ones(4, 21), model, torch.ones(5, dtype=torch.bool))
    with pytest.raises(ValueError):
        IKConfig(init_iterations=-1)
