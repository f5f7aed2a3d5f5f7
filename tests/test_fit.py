"""The fitter end to end on simulated evidence: initialisation, masking, symmetry, guards."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest
import torch

from handmotion.evaluate.metrics import evaluate_motion
from handmotion.evaluate.simulate import SimConfig, simulate
from handmotion.fit import fit, losses, mirror_observations, preset
from handmotion.fit.config import FitConfig, paper_stages
from handmotion.fit.init import initialize
from handmotion.geometry.rotations import axis_angle_to_rotmat
from handmotion.hand import load_hand_model, mirror_points
from handmotion.motion.synth import generate_motion

EVAL_SEED = 1_000_000_123  # evaluation seeds are >= 1e9, never used for training


@pytest.fixture(scope="module")
def model():
    return load_hand_model("openhand")


@pytest.fixture(scope="module")
def sim(model):
    truth = generate_motion(60, EVAL_SEED)
    return simulate(truth, model, seed=3, config=SimConfig(missing_fraction=0.3))


def quick(method: str, iterations=(30, 30)) -> FitConfig:
    return preset("paper", method=method, iterations=iterations)


def with_weights(config: FitConfig, **weights: float) -> FitConfig:
    """``config`` with ``weights`` (LossWeights fields) set in every stage."""
    return dataclasses.replace(config, stages=tuple(
        dataclasses.replace(s, weights=dataclasses.replace(s.weights, **weights)) for s in config.stages))


def test_initialisation_fills_gaps_with_slerp(sim, model):
    obs = sim.observations
    filled = initialize(obs, model, fill_gaps=True)
    raw = initialize(obs, model, fill_gaps=False)
    gap = np.flatnonzero(~obs.present)
    assert len(gap) > 0 and filled.source == "external"
    assert not raw.motion.valid[gap].any()
    # a frame inside a gap lies between its valid neighbours (translation is linear)
    t = int(gap[len(gap) // 2])
    prev = int(np.flatnonzero(obs.present[:t])[-1])
    nxt = t + int(np.flatnonzero(obs.present[t:])[0])
    a = (t - prev) / (nxt - prev)
    expected = (1 - a) * obs.init_transl[prev] + a * obs.init_transl[nxt]
    np.testing.assert_allclose(filled.motion.transl[t].numpy(), expected, atol=1e-12)


def test_initialisation_from_keypoints_alone(sim, model):
    obs = sim.observations
    bare = dataclasses.replace(obs, init_global_orient=None, init_hand_pose=None, init_transl=None, init_betas=None,
                               init_present=None)
    init = initialize(bare, model)
    assert init.source == "keypoints2d"
    present = torch.tensor(obs.present)
    z_true = sim.motion_cam.transl[present, 2].numpy()
    rel_err = np.abs(init.motion.transl[present, 2].numpy() - z_true) / z_true
    # A coarse fallback (a flat palm is a weak PnP target under 2 px noise): depth
    # within about a third; stage 1 then fits the 2D evidence from there.
    assert np.median(rel_err) < 0.35
    res = fit(bare, config=quick("stage1", (40, 0)), model=model)
    assert res.stages[0].history[-1]["kp2d"] < 0.8 * res.stages[0].history[0]["kp2d"]


def test_translation_acceleration_term_removes_jitter_not_motion(sim, model):
    """The default's acceleration term (fit/config.py) takes the frame-to-frame jitter out
    of the fitted translation, and brings it closer to the true translation."""
    on = preset("fast", method="stage1")
    assert on.stages[0].weights.transl_accel > 0
    off = with_weights(on, transl_accel=0.0)
    truth = sim.motion_cam.transl.to(torch.float64)

    def second_difference_rms(transl):
        return float((transl[2:] - 2 * transl[1:-1] + transl[:-2]).norm(dim=-1).pow(2).mean().sqrt())

    fitted = {name: fit(sim.observations, config=cfg, model=model).motion.transl.to(torch.float64)
              for name, cfg in (("on", on), ("off", off))}
    ratio = second_difference_rms(fitted["on"]) / second_difference_rms(fitted["off"])
    assert ratio < 0.6, ratio  # 0.32 measured
    err = {k: float((v - truth).norm(dim=-1).mean()) for k, v in fitted.items()}
    assert err["on"] < 0.9 * err["off"], err  # 33 mm against 45 measured


def test_orientation_acceleration_term_removes_jitter_not_accuracy(sim, model):
    """Stage 2's orientation acceleration term (fit/config.py, DEFAULT_ORIENT_ACCEL_WEIGHT)
    takes frame-to-frame jitter out of the fitted hand's orientation and joints, at the
    same PA-MPJPE (2D evidence: the pose residual does not run)."""
    on = preset("fast")
    assert on.stages[-1].weights.orient_accel > 0
    off = with_weights(on, orient_accel=0.0)
    motions = {name: fit(sim.observations, config=cfg, model=model).motion for name, cfg in (("on", on), ("off", off))}
    metrics = {k: evaluate_motion(m.joints(model).double(), sim.joints_cam) for k, m in motions.items()}
    jitter = {k: float(losses.rotation_acceleration_loss(axis_angle_to_rotmat(m.global_orient.double()), 30.0))
              for k, m in motions.items()}
    assert jitter["on"] < 0.75 * jitter["off"], jitter  # 0.59 measured
    assert metrics["on"]["RA-ACC"] < 0.9 * metrics["off"]["RA-ACC"], metrics  # 1.96 against 2.41 mm/frame²
    assert metrics["on"]["PA-MPJPE"] < 1.02 * metrics["off"]["PA-MPJPE"], metrics  # 1.99 against 2.00 mm


def test_stage1_improves_smoothness_and_keeps_pose(sim, model):
    slerp = fit(sim.observations, config=quick("slerp"), model=model)
    stage1 = fit(sim.observations, config=quick("stage1", (60, 0)), model=model)
    torch.testing.assert_close(stage1.motion.hand_pose, slerp.motion.hand_pose, atol=1e-5, rtol=0)
    m_slerp = evaluate_motion(slerp.motion.joints(model).double(), sim.joints_cam)
    m_stage1 = evaluate_motion(stage1.motion.joints(model).double(), sim.joints_cam)
    assert m_stage1["RA-ACC"] < m_slerp["RA-ACC"]
    hist = stage1.stages[0].history
    assert hist[-1]["kp2d"] < hist[0]["kp2d"]


def test_left_hand_is_mirrored_in_and_out(sim, model):
    right = fit(sim.observations, config=quick("stage1", (20, 0)), model=model)
    left_obs = mirror_observations(sim.observations)
    assert left_obs.side == "left"
    left = fit(left_obs, config=quick("stage1", (20, 0)), model=model)
    assert left.motion.side == "left"
    torch.testing.assert_close(left.motion.mirrored().global_orient, right.motion.global_orient, atol=1e-4, rtol=0)
    torch.testing.assert_close(mirror_points(left.motion.transl), right.motion.transl, atol=1e-5, rtol=0)


def test_mirrored_observations_project_consistently(sim, model):
    obs = sim.observations
    back = mirror_observations(mirror_observations(obs))
    np.testing.assert_allclose(back.keypoints2d_px, obs.keypoints2d_px, atol=1e-9)


def test_per_frame_method_marks_missing_frames_invalid(sim, model):
    res = fit(sim.observations, config=quick("per-frame"), model=model)
    assert torch.equal(res.motion.valid, torch.tensor(sim.observations.present))
    assert res.stages == []


def test_divergence_guard_restarts_at_half_lr(sim, model, monkeypatch):
    from handmotion.fit import optimize

    calls = {"n": 0}
    original = optimize._Problem.terms

    def flaky(self, stage):
        out = original(self, stage)
        calls["n"] += 1
        if calls["n"] == 3:  # the first attempt blows up on its third iteration
            out["kp2d"] = out["kp2d"] * float("nan")
        return out

    monkeypatch.setattr(optimize._Problem, "terms", flaky)
    res = fit(sim.observations, config=quick("stage1", (10, 0)), model=model)
    report = res.stages[0]
    assert report.restarts == 1 and report.final_lr == pytest.approx(0.025)
    assert len(report.history) == 11  # a full restarted run plus the final evaluation
    assert all(np.isfinite(h["total"]) for h in report.history)


def test_learning_rate_schedule_steps_then_anneals(sim, model, monkeypatch):
    paper = preset("paper").stages[0]  # StepLR(200, 0.7) over 400 iterations, no anneal
    opt = torch.optim.Adam([torch.zeros(1, requires_grad=True)], lr=paper.lr)
    step_lr = torch.optim.lr_scheduler.StepLR(opt, step_size=paper.lr_step, gamma=paper.lr_gamma)
    for t in range(paper.iterations):
        assert paper.learning_rate(paper.lr, t) == opt.param_groups[0]["lr"]
        opt.step()
        step_lr.step()
    stage = dataclasses.replace(quick("stage1", (20, 0)).stages[0], lr_step=10, lr_gamma=0.5, lr_anneal=0.25,
                                lr_warmup=0.2)
    # up from a quarter over the first 4 iterations, halved at 10, then linear towards zero
    # over the last 5
    assert [stage.learning_rate(0.05, t) for t in (0, 2, 3, 9, 10, 15, 16, 19)] == pytest.approx(
        [0.05 / 4, 0.05 * 3 / 4, 0.05, 0.05, 0.025, 0.025, 0.025 * 4 / 5, 0.025 / 5])
    for field in ("lr_anneal", "lr_warmup"):
        with pytest.raises(ValueError, match=field):
            dataclasses.replace(stage, **{field: 1.5})

    seen = []
    original = torch.optim.Adam.step

    def recording(self, *args, **kwargs):
        seen.append(self.param_groups[0]["lr"])
        return original(self, *args, **kwargs)

    monkeypatch.setattr(torch.optim.Adam, "step", recording)
    config = dataclasses.replace(quick("stage1", (20, 0)), stages=(stage,))
    fit(sim.observations, config=config, model=model)
    assert seen == [stage.learning_rate(stage.lr, t) for t in range(20)]


def test_fit_is_deterministic(sim, model):
    a = fit(sim.observations, config=quick("stage1", (15, 0)), model=model)
    b = fit(sim.observations, config=quick("stage1", (15, 0)), model=model)
    assert torch.equal(a.motion.transl, b.motion.transl)


def test_presets_carry_the_paper_coefficients():
    cfg = preset("paper")
    s1, s2 = cfg.stages
    assert (s1.weights.orient, s1.weights.transl, s1.weights.orient_smooth, s1.weights.transl_smooth,
            s1.weights.shape, s1.weights.kp2d) == (3.0, 1.0, 1.0, 5.0, 3.0, 0.05)
    assert (s2.weights.orient, s2.weights.transl, s2.weights.orient_smooth, s2.weights.shape, s2.weights.kp2d,
            s2.weights.prior) == (2.0, 1.0, 1.0, 10.0, 0.05, 300.0)
    assert s1.lr == 0.05 and "latent" in s2.variables and "latent" not in s1.variables
    with pytest.raises(ValueError, match="method"):
        preset("default", method="magic")


def test_stage2_with_the_shipped_prior_beats_the_per_frame_initialisation(model):
    """The issue's acceptance case: 30% of frames missing; stage 2 lowers PA-MPJPE
    against the per-frame initialisation and divides its RA-ACC by at least 3."""
    truth = generate_motion(128, EVAL_SEED + 1)
    sim = simulate(truth, model, seed=4, config=SimConfig(missing_fraction=0.3))
    per_frame = fit(sim.observations, config=preset("fast", method="per-frame"), model=model)
    hmp = fit(sim.observations, config=preset("fast"), model=model)
    present = torch.from_numpy(sim.present)
    m_init = evaluate_motion(per_frame.motion.joints(model).double(), sim.joints_cam, mask=present)
    m_fit = evaluate_motion(hmp.motion.joints(model).double(), sim.joints_cam)
    assert m_fit["PA-MPJPE"] < m_init["PA-MPJPE"]
    assert m_fit["RA-ACC"] * 3 <= m_init["RA-ACC"]
    # frames without any evidence: the prior's infilling beats SLERP between the neighbours
    slerp = fit(sim.observations, config=preset("fast", method="slerp"), model=model)
    gap = ~present
    gap_fit = evaluate_motion(hmp.motion.joints(model).double(), sim.joints_cam, mask=gap)["PA-MPJPE"]
    gap_slerp = evaluate_motion(slerp.motion.joints(model).double(), sim.joints_cam, mask=gap)["PA-MPJPE"]
    assert gap_fit < gap_slerp


def test_default_preset_documents_its_departures_from_the_paper():
    s1, s2 = preset("default").stages
    assert (s1.weights.orient, s2.weights.orient, s2.weights.transl_smooth, s2.weights.prior) == (10.0, 10.0, 5.0, 3.0)
    assert preset("default").shape_prior_centre == "init" and preset("paper").shape_prior_centre == "zero"
    assert "pose_residual" in s2.variables and (s2.weights.residual, s2.weights.residual_smooth) == (10.0, 3.0)
    assert all("pose_residual" not in s.variables for s in preset("paper").stages)
    assert preset("default").handedness_ramp == preset("fast").handedness_ramp == (0.5, 0.9)
    assert preset("paper").handedness_ramp is None
    assert preset("default").kp2d_reference_px == preset("fast").kp2d_reference_px == 250.0
    assert preset("paper").kp2d_reference_px is None
    assert preset("default").kp2d_reference_lightens and preset("fast").kp2d_reference_lightens
    assert not preset("paper").kp2d_reference_lightens
    assert preset("default").kp2d_scale(500.0) == pytest.approx(0.25) and preset("paper").kp2d_scale(500.0) == 1.0
    assert preset("default").init_shape_sd_m == preset("fast").init_shape_sd_m == 0.01
    assert preset("paper").init_shape_sd_m is None
    assert preset("default").init_ik_sweeps == preset("fast").init_ik_sweeps == 6 and preset("paper").init_ik_sweeps is None


def test_pose_residual_runs_only_with_3d_landmarks(sim, model):
    """Without 3D evidence the residual would be held by the 2D term alone: ``fit`` drops it
    and the result records the config that ran."""
    config = preset("fast", iterations=(2, 3))
    assert sim.observations.landmarks3d is None
    result = fit(sim.observations, config=config, model=model)
    assert "pose_residual" not in result.config.stages[-1].variables
    assert "residual" not in result.stages[-1].final
    assert "pose_residual" not in result.motion.meta["fit_config"]["stages"][-1]["variables"]
    # the local pose's acceleration term, which holds the residual's jitter, goes with it
    assert config.stages[-1].weights.pose_accel > 0 and result.config.stages[-1].weights.pose_accel == 0
    assert "pose_accel" not in result.stages[-1].final


def test_pose_acceleration_term_removes_finger_jitter(sim, model):
    """Stage 2's acceleration term of the whole local pose (fit/config.py,
    DEFAULT_POSE_ACCEL_WEIGHT) takes out of the fitted fingers the frame-to-frame jitter that
    the pose residual follows on noisy 3D landmarks, at about the same PA-MPJPE."""
    rng = np.random.default_rng(0)
    landmarks = sim.joints_cam.numpy() + rng.normal(0.0, 0.008, sim.joints_cam.shape)  # 8 mm per axis
    landmarks[~np.asarray(sim.present)] = 0.0  # no evidence there
    obs = sim.observations.replace(landmarks3d=landmarks)
    on = preset("fast")
    assert on.stages[-1].weights.pose_accel > 0
    off = with_weights(on, pose_accel=0.0)  # stage 2's only: stage 1 has no pose_accel
    results = {name: fit(obs, config=cfg, model=model) for name, cfg in (("on", on), ("off", off))}
    assert "pose_accel" in results["on"].stages[-1].final and "pose_accel" not in results["off"].stages[-1].final
    motions = {k: r.motion for k, r in results.items()}
    jitter = {k: float(losses.rotation_acceleration_loss(axis_angle_to_rotmat(m.hand_pose.double()), 30.0))
              for k, m in motions.items()}
    pa = {k: evaluate_motion(m.joints(model).double(), sim.joints_cam)["PA-MPJPE"] for k, m in motions.items()}
    assert jitter["on"] < 0.95 * jitter["off"], jitter  # 60.7 against 67.5 rad^2/s^4 measured (truth: 39.2)
    assert pa["on"] < 1.02 * pa["off"], pa  # 1.91 against 1.94 mm


def test_fit_leaves_the_prior_trainable_and_gradient_free(sim, model):
    """Only the latent is optimised: the prior's weights take no gradient during the fit
    (backward skips them) and are trainable again afterwards."""
    from handmotion.prior import load_prior

    prior = load_prior("default")
    fit(sim.observations, prior=prior, config=preset("fast", iterations=(2, 3)), model=model)
    assert all(p.requires_grad and p.grad is None for p in prior.parameters())


def test_subnormals_are_flushed_inside_the_block_and_restored_after():
    from handmotion.runtime import _denormals_flushed, flushed_denormals

    tiny = torch.tensor([1e-40], dtype=torch.float32)  # subnormal in float32
    assert not _denormals_flushed() and float(tiny * 1.0) > 0
    with flushed_denormals():
        assert _denormals_flushed() and float(tiny * 1.0) == 0.0
        with flushed_denormals():
            pass
        assert _denormals_flushed()  # a nested block restores the outer mode, not "off"
    assert not _denormals_flushed() and float(tiny * 1.0) > 0


def test_pose_residual_reaches_what_the_prior_does_not_decode(sim, model):
    """With 3D landmarks (here exact: the true joints) a free residual on the decoded pose
    fits them closer than the prior alone; its size term holds it: the heavier the weight,
    the smaller the residual."""
    landmarks = sim.joints_cam.numpy().copy()
    landmarks[~sim.present] = 0.0  # no evidence there: confidence 0
    obs = sim.observations.replace(landmarks3d=landmarks)

    def variant(weight=None):
        """``quick`` with the 3D term as the only evidence of stage 2; ``weight``: the residual's size weight (None: none)."""
        s1, s2 = quick("hmp").stages
        extra = () if weight is None else ("pose_residual",)
        s2 = dataclasses.replace(s2, variables=s2.variables + extra,
                                 weights=dataclasses.replace(s2.weights, kp2d=0.0, landmarks3d=1e5, residual=weight or 0.0))
        return dataclasses.replace(quick("hmp"), stages=(s1, s2))

    plain, free, light, heavy = (fit(obs, config=variant(w), model=model).stages[-1].final for w in (None, 0.0, 10.0, 1e3))
    assert "residual" not in plain and "residual" not in free
    assert free["landmarks3d"] < 0.5 * plain["landmarks3d"]
    assert heavy["residual"] < 0.05 * light["residual"]
    assert light["landmarks3d"] < heavy["landmarks3d"]


def test_pose_residual_is_linear_over_frames_without_evidence(sim, model):
    """On the frames without evidence the applied residual is the linear blend (in time)
    of the nearest frames with evidence, whatever the variable holds there."""
    from handmotion.fit.evidence import Evidence
    from handmotion.fit.optimize import _Problem
    from handmotion.prior import load_prior

    evidence = Evidence.from_observations(sim.observations.replace(landmarks3d=sim.joints_cam.numpy().copy()))
    assert (~sim.present).any()  # the simulated track has a gap
    problem = _Problem(evidence, initialize(evidence, model), model, load_prior("default"), preset("default"), torch.float32)
    r = torch.randn_like(problem.vars["pose_residual"])
    with torch.no_grad():
        problem.vars["pose_residual"].copy_(r)
    applied = problem.residual()
    has = evidence.confidence.sum(-1) > 0
    assert torch.equal(applied[has], r[has])
    gap = torch.nonzero(~has).flatten()
    f = int(gap[len(gap) // 2])
    before, after = int(torch.nonzero(has[:f]).max()), f + int(torch.nonzero(has[f:]).min())
    t = evidence.times_s
    a = float((t[f] - t[before]) / (t[after] - t[before]))
    assert torch.allclose(applied[f], (1 - a) * r[before] + a * r[after], atol=1e-6)


def test_gap_pose_slerp_returns_slerp_between_the_fitted_poses(sim, model):
    """``gap_pose="slerp"``: the returned local pose of frames without evidence is SLERP
    between the fitted poses either side, the frames with evidence are the fit's own;
    "fitted" returns what the prior decoded there, which is not that."""
    from handmotion.fit.evidence import Evidence
    from handmotion.geometry.interpolate import fill_gaps_axis_angle

    obs = sim.observations.replace(landmarks3d=sim.joints_cam.numpy().copy())
    ev = Evidence.from_observations(obs)
    has = ev.confidence.sum(-1) > 0
    fitted, slerped = (fit(obs, config=dataclasses.replace(quick("hmp", (5, 10)), gap_pose=g), model=model).motion.hand_pose
                       for g in ("fitted", "slerp"))
    assert torch.allclose(slerped[has], fitted[has])
    assert torch.allclose(slerped, fill_gaps_axis_angle(fitted, has, ev.times_s), atol=1e-5)
    assert (slerped[~has] - fitted[~has]).abs().max() > 1e-3
    assert preset("default").gap_pose == preset("fast").gap_pose == "slerp" and preset("paper").gap_pose == "fitted"


def test_gap_anchor_fraction_fills_weak_frames_from_strong_ones(sim, model):
    """``gap_anchor_fraction``: frames with evidence whose summed confidence is below that
    fraction of the track's median get SLERP between the nearest stronger frames, like the
    gap frames, and the stronger frames keep the fit's own pose."""
    from handmotion.fit.evidence import Evidence
    from handmotion.geometry.interpolate import fill_gaps_axis_angle

    conf = sim.observations.confidence.copy()
    has = conf.sum(-1) > 0
    weak = np.zeros_like(has)
    weak[np.flatnonzero(has)[3:40:6]] = True  # every sixth frame with evidence: a tenth of its confidence
    conf[weak] *= 0.1
    obs = sim.observations.replace(confidence=conf, landmarks3d=sim.joints_cam.numpy().copy())
    base = dataclasses.replace(quick("hmp", (5, 10)), gap_pose="slerp")
    plain_res = fit(obs, config=base, model=model)
    anchored_res = fit(obs, config=dataclasses.replace(base, gap_anchor_fraction=0.5), model=model)
    plain, anchored = plain_res.motion.hand_pose, anchored_res.motion.hand_pose
    # the fit records how many frames with evidence got the interpolated pose
    assert (plain_res.motion.meta["weak_frames_interpolated"], anchored_res.motion.meta["weak_frames_interpolated"]) \
        == (0, int(weak.sum()))
    strong = torch.as_tensor(has & ~weak)
    assert torch.allclose(anchored[strong], plain[strong])
    times = Evidence.from_observations(obs).times_s
    assert torch.allclose(anchored, fill_gaps_axis_angle(plain, strong, times), atol=1e-5)
    assert (anchored[torch.as_tensor(weak)] - plain[torch.as_tensor(weak)]).abs().max() > 1e-3
    with pytest.raises(ValueError, match="gap_anchor_fraction"):
        dataclasses.replace(base, gap_anchor_fraction=0.0)
    assert preset("default").gap_anchor_fraction == preset("fast").gap_anchor_fraction == 0.75
    assert preset("paper").gap_anchor_fraction is None


def test_handedness_ramp_weighs_keypoints_by_the_detectors_certainty(sim, model):
    """Confidence x clip((max(s, 1 - s) - lo) / (hi - lo), 0, 1): a frame whose side the
    detector cannot tell (s = 0.5) carries no evidence, one it is sure of either way (s = 0
    or 1) keeps its confidence; the result's frame confidence stays the detector's."""
    from handmotion.fit.evidence import Evidence

    T = sim.observations.num_frames
    frames = np.flatnonzero(sim.observations.present)[:4]  # detected frames
    score = np.full(T, 0.95)
    score[frames] = [0.5, 0.7, 0.3, 0.0]
    ev = Evidence.from_observations(sim.observations.replace(handedness_score=score))
    weighted = ev.weighted_by_handedness(0.5, 0.9)
    ratio = np.ones(T)
    ratio[frames[:3]] = [0.0, 0.5, 0.5]
    assert (ev.confidence[frames].sum(-1) > 0).all()
    torch.testing.assert_close(weighted.confidence, ev.confidence * torch.tensor(ratio)[:, None])
    config = dataclasses.replace(preset("fast", iterations=(2, 3)), handedness_ramp=(0.5, 0.9))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # Observations' read-only arrays are copied, not wrapped
        result = fit(sim.observations.replace(handedness_score=score), config=config, model=model)
    assert result.motion.meta["fit_config"]["handedness_ramp"] == (0.5, 0.9)
    # without a handedness score nothing is weighed, and the result records that
    assert sim.observations.handedness_score is None
    assert fit(sim.observations, config=config, model=model).config.handedness_ramp is None
    torch.testing.assert_close(result.motion.frame_confidence, ev.confidence.mean(-1))
    with pytest.raises(ValueError, match="handedness_ramp"):
        dataclasses.replace(config, handedness_ramp=(0.9, 0.5))


def test_2d_weight_for_a_reference_hand_size(sim, model):
    """``kp2d_reference_px``: the 2D term of a hand smaller than the reference times
    (reference / the track's hand size)^2, and of a larger hand as it is. At the track's own
    hand size and at half of it nothing changes; a reference 10x the hand weighs the 2D term
    100x, and the fitted hand then reprojects closer to its keypoints; with
    ``kp2d_reference_lightens`` a reference half the hand weighs it 0.25x, and the hand
    reprojects further from them."""
    from handmotion.fit.evidence import Evidence
    from handmotion.geometry.camera import project_points

    obs = sim.observations
    K2 = obs.K.copy()
    K2[:2] *= 2.0
    big = obs.replace(K=K2, keypoints2d_px=obs.keypoints2d_px * 2.0, image_size=tuple(2 * s for s in obs.image_size))
    size = Evidence.from_observations(obs).hand_size_px
    assert Evidence.from_observations(big).hand_size_px == pytest.approx(2.0 * size)
    base = dataclasses.replace(preset("fast", iterations=(5, 10)), kp2d_reference_px=None,
                               kp2d_reference_lightens=False)  # image pixels

    def reprojection_px(config):
        motion = fit(obs, config=config, model=model).motion
        with torch.no_grad():
            kp = project_points(motion.to(torch.float32).joints(model).double(), torch.tensor(obs.K))
        err = torch.linalg.norm(kp - torch.tensor(obs.keypoints2d_px), dim=-1)
        return motion, float((err * torch.tensor(obs.confidence > 0)).sum() / (obs.confidence > 0).sum())

    plain, err_plain = reprojection_px(base)
    for reference in (size, 0.5 * size):
        same, _ = reprojection_px(dataclasses.replace(base, kp2d_reference_px=reference))
        torch.testing.assert_close(same.hand_pose, plain.hand_pose)
        torch.testing.assert_close(same.transl, plain.transl)
    heavy, err_heavy = reprojection_px(dataclasses.replace(base, kp2d_reference_px=10.0 * size))
    assert err_heavy < 0.95 * err_plain  # 0.91x on one machine, under 0.9x on another: 15 iterations of Adam
    assert heavy.meta["kp2d_weight_scale"] == pytest.approx(100.0) and plain.meta["kp2d_weight_scale"] == 1.0
    assert heavy.meta["hand_size_px"] == pytest.approx(size, abs=0.05)
    # kp2d_reference_lightens: a hand larger than the reference gets the 2D term lighter too
    light, err_light = reprojection_px(dataclasses.replace(base, kp2d_reference_px=0.5 * size,
                                                           kp2d_reference_lightens=True))
    assert light.meta["kp2d_weight_scale"] == pytest.approx(0.25, rel=1e-3)
    assert err_light > 1.05 * err_plain
    with pytest.raises(ValueError, match="kp2d_reference_px"):
        dataclasses.replace(base, kp2d_reference_px=0.0)


def test_gap_root_fraction_solves_the_root_over_weak_frames_too(sim, model):
    """``gap_root_fraction``: frames with evidence whose summed confidence is below that
    fraction of the track's median get the root of the gap solve (the minimiser of the last
    stage's smoothness terms given the other frames), as frames without evidence do; without
    it Adam leaves them elsewhere."""
    from handmotion.fit import gaps
    from handmotion.fit.evidence import Evidence

    conf = sim.observations.confidence.copy()
    has = conf.sum(-1) > 0
    weak = np.zeros_like(has)
    weak[np.flatnonzero(has)[3:40:6]] = True  # every sixth frame with evidence: a tenth of its confidence
    conf[weak] *= 0.1
    obs = sim.observations.replace(confidence=conf)
    evidence = Evidence.from_observations(obs)
    free = (~(evidence.confidence.sum(-1) > 0) & ~initialize(evidence, model).present) | torch.as_tensor(weak)
    base = dataclasses.replace(preset("fast", iterations=(5, 20)), gap_transl_accel=None, gap_orient_accel=None)
    plain = fit(obs, config=dataclasses.replace(base, gap_root_fraction=None), model=model).motion
    solved = fit(obs, config=dataclasses.replace(base, gap_root_fraction=0.5), model=model).motion
    w = base.stages[-1].weights
    assert torch.allclose(gaps.solve_path(solved.transl, free, evidence.frame_rate, w.transl_smooth, w.transl_accel),
                          solved.transl, atol=1e-6)
    assert torch.allclose(gaps.solve_rotations(solved.global_orient, free, evidence.frame_rate, w.orient_smooth,
                                               w.orient_accel), solved.global_orient, atol=1e-5)
    unsolved = gaps.solve_path(plain.transl, free, evidence.frame_rate, w.transl_smooth, w.transl_accel)
    assert (unsolved - plain.transl)[torch.as_tensor(weak)].abs().max() > 1e-4
    with pytest.raises(ValueError, match="gap_root_fraction"):
        dataclasses.replace(base, gap_root_fraction=0.0)
    assert all(preset(name).gap_root_fraction is None for name in ("default", "fast", "paper"))  # tried, not shipped


def test_solved_gap_root_is_the_minimiser_of_its_smoothness(sim, model):
    """``solve_gap_root``: on the frames with neither evidence nor an initial estimate, the
    returned translation and orientation are the minimiser of the last stage's smoothness
    terms given the other frames (solving them again changes nothing); Adam alone leaves
    them elsewhere."""
    from handmotion.fit import gaps
    from handmotion.fit.evidence import Evidence

    obs = sim.observations
    evidence = Evidence.from_observations(obs)
    free = ~(evidence.confidence.sum(-1) > 0) & ~initialize(evidence, model).present
    assert int(free.sum()) >= 5
    base = dataclasses.replace(preset("fast", iterations=(5, 20)), gap_transl_accel=None,
                               gap_orient_accel=None)  # the stages' weights
    plain = fit(obs, config=dataclasses.replace(base, solve_gap_root=False), model=model)
    solved = fit(obs, config=base, model=model)
    w = base.stages[-1].weights
    transl = solved.motion.transl
    again = gaps.solve_path(transl, free, evidence.frame_rate, w.transl_smooth, w.transl_accel)
    assert torch.allclose(again, transl, atol=1e-6)
    orient = solved.motion.global_orient
    assert torch.allclose(gaps.solve_rotations(orient, free, evidence.frame_rate, w.orient_smooth, w.orient_accel),
                          orient, atol=1e-5)
    unsolved = gaps.solve_path(plain.motion.transl, free, evidence.frame_rate, w.transl_smooth, w.transl_accel)
    assert (unsolved - plain.motion.transl)[free].abs().max() > 1e-4
    heavy = fit(obs, config=dataclasses.replace(base, gap_transl_accel=3.0), model=model).motion.transl
    assert torch.allclose(gaps.solve_path(heavy, free, evidence.frame_rate, w.transl_smooth, 3.0), heavy, atol=1e-6)
    assert not torch.allclose(gaps.solve_path(heavy, free, evidence.frame_rate, w.transl_smooth, w.transl_accel),
                              heavy, atol=1e-4)
    turning = fit(obs, config=dataclasses.replace(base, gap_orient_accel=1.0), model=model).motion.global_orient
    assert torch.allclose(gaps.solve_rotations(turning, free, evidence.frame_rate, w.orient_smooth, 1.0), turning, atol=1e-5)
    assert not torch.allclose(gaps.solve_orientation(turning, free, evidence.frame_rate), turning, atol=1e-3)
    assert preset("default").solve_gap_root and preset("fast").solve_gap_root and not preset("paper").solve_gap_root
    assert preset("default").gap_transl_accel == preset("fast").gap_transl_accel == 3.0
    assert preset("default").gap_orient_accel == preset("fast").gap_orient_accel == 0.1
    assert preset("paper").gap_orient_accel is None
    with pytest.raises(ValueError, match="gap_orient_accel"):
        dataclasses.replace(base, gap_orient_accel=-1.0)


def test_initial_shape_from_noisy_landmarks(sim, model):
    """``FitConfig.init_shape_sd_m``: on landmarks with 8 mm of noise the initial shape
    from noise-corrected bone lengths has bone lengths closer to the true hand's than the
    IK's own shape fit, and ``fit`` initialises with it."""
    g = np.random.default_rng(0)
    joints = sim.joints_cam.numpy()
    landmarks = joints - joints.mean(1, keepdims=True) + g.normal(scale=0.008, size=joints.shape)
    obs = dataclasses.replace(sim.observations, landmarks3d=landmarks, init_global_orient=None, init_hand_pose=None,
                              init_transl=None, init_betas=None, init_present=None)

    def bone_error(betas):
        rest = lambda b: model.joints_only(torch.zeros(3), torch.zeros(15, 3), b.float())  # noqa: E731
        true, fitted = rest(sim.motion_cam.betas), rest(betas)
        bones = [(j, parent) for j, parent in enumerate((0, 0, 1, 2, 3, 0, 5, 6, 7, 0, 9, 10, 11, 0, 13, 14, 15, 0, 17, 18, 19)) if j]
        return float(np.mean([abs((true[j] - true[p]).norm() - (fitted[j] - fitted[p]).norm()) for j, p in bones]))

    own = initialize(obs, model).motion.betas
    corrected = initialize(obs, model, shape_sd_m=0.0055).motion.betas
    assert bone_error(corrected) < 0.75 * bone_error(own)  # 1.1 mm against 1.8
    res = fit(obs, config=dataclasses.replace(quick("stage1", (2, 0)), init_shape_sd_m=0.0055), model=model)
    torch.testing.assert_close(res.init.motion.betas, corrected)


def test_initial_ik_restarts_from_neighbours(sim, model):
    """``FitConfig.init_ik_sweeps``: on landmarks with the palm joints of some frames
    missing, the initial IK restarted from the neighbours either side is closer to the
    true joints than its own warm starts, and ``fit`` initialises with it."""
    g = np.random.default_rng(1)
    joints = sim.joints_cam.numpy()
    landmarks = joints - joints.mean(1, keepdims=True) + g.normal(scale=0.003, size=joints.shape)
    confidence = np.array(sim.observations.confidence)
    confidence[::4, [0, 5, 17]] = 0.0  # wrist, index and pinky MCPs missing on every 4th frame
    obs = dataclasses.replace(sim.observations, landmarks3d=landmarks, confidence=confidence, init_global_orient=None,
                              init_hand_pose=None, init_transl=None, init_betas=None, init_present=None)

    def error_mm(init):  # hand-centred joints against the truth, frames with an estimate
        fitted = init.motion.joints(model).detach().numpy()
        centred = lambda x: x - x.mean(1, keepdims=True)  # noqa: E731
        return 1000 * np.linalg.norm(centred(fitted) - centred(joints), axis=-1).mean(-1)[init.present.numpy()]

    own, swept = initialize(obs, model), initialize(obs, model, ik_sweeps=6)
    assert error_mm(swept).mean() < 0.9 * error_mm(own).mean()  # 5.1 mm against 6.0
    assert error_mm(swept).max() < 0.5 * error_mm(own).max()  # the worst frame: 10.1 mm against 26.7
    res = fit(obs, config=dataclasses.replace(quick("stage1", (2, 0)), init_ik_sweeps=6), model=model)
    torch.testing.assert_close(res.init.motion.hand_pose, swept.motion.hand_pose)
    with pytest.raises(ValueError, match="init_ik_sweeps"):
        dataclasses.replace(preset("default"), init_ik_sweeps=0)
