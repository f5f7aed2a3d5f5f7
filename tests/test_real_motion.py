"""Protocol 1 (real-motion, issue 12): the simulated detector, the rows' helpers, the
targets; on the shared Leap recordings the ``--quick`` run and the fixed point (exact
evidence: every pose-fitting row stays within 0.5 mm of its per-frame initialisation)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from handmotion.evaluate import real_motion as rm
from handmotion.geometry.camera import default_intrinsics


def _straight_hand(T: int = 90) -> tuple[torch.Tensor, torch.Tensor]:
    """(T, 21, 3) a flat right hand 0.5 m in front of a camera, moving slowly; mask without joint 0."""
    base = torch.zeros(21, 3, dtype=torch.float64)
    for f, chain in enumerate(rm.FINGER_CHAINS.values()):
        for k, j in enumerate(chain):
            base[j] = torch.tensor([0.02 * (f - 2), -0.03 * (k + 1), 0.0], dtype=torch.float64)
    t = torch.arange(T, dtype=torch.float64)[:, None, None] / 30.0
    joints = base + torch.tensor([0.0, 0.0, 0.5], dtype=torch.float64) + 0.01 * torch.sin(t) * torch.tensor([1.0, 0, 0])
    mask = torch.ones(T, 21, dtype=torch.bool)
    mask[:, rm.MASKED_JOINT] = False
    return joints, mask


def test_exact_evidence_is_exact_and_masks_the_palm_joint():
    joints, mask = _straight_hand()
    K = default_intrinsics(1280, 720)
    obs, gap = rm.simulate_detector(joints, mask, K, np.random.default_rng(0), rm.EXACT)
    assert not gap.any() and obs.present.all()
    assert np.allclose(obs.confidence[:, 1:], 1.0) and np.all(obs.confidence[:, rm.MASKED_JOINT] == 0)
    centred = joints - joints[:, 1:].mean(1, keepdim=True)
    assert np.allclose(obs.landmarks3d, centred.numpy(), atol=1e-12)


def test_detector_noise_gaps_and_dropout_have_the_asked_statistics():
    joints, mask = _straight_hand(T=600)
    sim = rm.DetectorSim()
    obs, gap = rm.simulate_detector(joints, mask, default_intrinsics(1280, 720), np.random.default_rng(1), sim)
    assert not gap[0] and not gap[-1]
    edges = np.flatnonzero(np.diff(gap.astype(int)))
    lengths = (edges[1::2] - edges[::2]) / 30.0
    assert len(lengths) >= 1 and all(sim.gap_s[0] - 0.05 <= n <= sim.gap_s[1] + 0.05 for n in lengths)
    conf = obs.confidence[obs.present][:, 1:]
    assert abs((conf == 0).mean() - sim.joint_dropout) < 0.02
    err = obs.landmarks3d[obs.present][:, 1:] - (joints - joints[:, 1:].mean(1, keepdim=True)).numpy()[obs.present][:, 1:]
    expected = math.hypot(sim.landmark_noise_m, sim.landmark_corr_noise_m)
    assert 0.7 * expected < err.std() < 1.3 * expected
    # the correlated part: neighbouring frames' errors are correlated, the independent part is not
    d = err[1:] - err[:-1]
    assert d.std() < err.std() * math.sqrt(2) * 0.8


def test_finger_flexion_and_interpolation():
    joints, mask = _straight_hand(T=4)
    assert torch.allclose(rm.finger_flexion(joints), torch.zeros(4, 5, dtype=torch.float64), atol=1e-6)
    bent = joints.clone()
    bent[:, 8] = bent[:, 7] + torch.tensor([0.0, 0.0, -0.01], dtype=torch.float64)  # index tip bent 90 degrees
    assert torch.allclose(rm.finger_flexion(bent)[:, 1], torch.full((4,), math.pi / 2, dtype=torch.float64))
    obs, _ = rm.simulate_detector(joints, mask, default_intrinsics(1280, 720), np.random.default_rng(0), rm.EXACT)
    present = np.array([True, False, False, True])
    lm = np.asarray(obs.landmarks3d).copy()
    lm[1:3] = 0.0
    conf = np.asarray(obs.confidence).copy()
    conf[1:3] = 0.0
    filled = rm.interpolate_landmarks(obs.replace(present=present, confidence=conf, landmarks3d=lm))
    assert torch.allclose(filled[1], (2 * torch.tensor(lm[0]) + torch.tensor(lm[3])) / 3)


def test_still_hand_scores_the_recorded_motions_own_acceleration():
    """A hand moved rigidly scores 0; fingers shaking by +-d on alternate frames score
    their acceleration 4 d on every non-root joint with ground truth (the root's is 0)."""
    joints, mask = _straight_hand(T=12)
    rigid = rm.RealSequence("rigid", None, joints, mask, torch.zeros(12, dtype=torch.bool))
    assert rm.still_hand_acceleration([rigid]) == pytest.approx(0.0, abs=1e-9)
    d = 0.002  # metres
    shaking = joints.clone()
    sign = torch.tensor([(-1.0) ** t for t in range(12)], dtype=torch.float64)[:, None]
    others = [j for j in range(21) if j not in (rm.ROOT, rm.MASKED_JOINT)]
    shaking[:, others, 2] += d * sign
    seq = rm.RealSequence("shaking", None, shaking, mask, torch.zeros(12, dtype=torch.bool))
    assert rm.still_hand_acceleration([seq]) == pytest.approx(4 * d * 1000 * len(others) / (len(others) + 1), rel=1e-9)


def test_targets_compare_stage2_with_each_reference():
    rows = {r: {"metrics": {"PA-MPJPE": 10.0, "PA-MPJPE gaps": 10.0, "RA-ACC": 10.0}} for r in ("landmarks", "interpolation", "per-frame")}
    rows["ik-floor"] = {"metrics": {"PA-MPJPE": 3.0}}
    rows["hmp"] = {"metrics": {"PA-MPJPE": 7.0, "PA-MPJPE gaps": float("nan"), "RA-ACC": 1.0}}
    got = {t["target"]: t["reached"] for t in rm.check_targets(rows)}
    assert got == {"PA-MPJPE <= 2 x IK floor": False, "PA-MPJPE <= 0.8 x raw landmarks": True,
                   "gap PA-MPJPE <= 0.85 x interpolation": None, "RA-ACC <= per-frame / 5": True,
                   "PA-MPJPE the best row": True}


def _leap(shared_data):
    folder = shared_data / "real_motion" / "leap"
    if not folder.is_dir():
        pytest.skip(f"{folder} not found")
    return folder


def test_quick_protocol_on_the_validation_recording(shared_data, tmp_path):
    _leap(shared_data)
    report = rm.run_real_motion(quick=True, out_dir=tmp_path, progress=False, data_root=shared_data)
    assert (tmp_path / "real_motion.md").is_file() and (tmp_path / "real_motion.json").is_file()
    assert report["still_hand_ra_acc"] > 0 and "RA-ACC of a hand held still" in (tmp_path / "real_motion.md").read_text()
    rows = {r: v["metrics"] for r, v in report["rows"].items()}
    for row, metrics in rows.items():
        for key in ("PA-MPJPE", "RA-ACC"):
            assert metrics[key] is not None and math.isfinite(metrics[key]), (row, key)
        if row not in rm.DETECTED_ONLY_ROWS:
            assert metrics["PA-MPJPE gaps"] is not None and math.isfinite(metrics["PA-MPJPE gaps"]), row
    # the hand model represents real motion to a few mm; the noisy evidence is far worse
    assert rows["ik-floor"]["PA-MPJPE"] < 4.0 < rows["landmarks"]["PA-MPJPE"]
    # stage 2 beats per-frame IK and removes most of its jitter
    assert rows["hmp"]["PA-MPJPE"] < rows["per-frame"]["PA-MPJPE"]
    assert rows["hmp"]["RA-ACC"] < 0.5 * rows["per-frame"]["RA-ACC"]


def test_fixed_point_exact_evidence_keeps_the_initialisation(shared_data):
    """With exact evidence the fit must not pull a near-perfect start away from the truth.
    grab__right_12 (a fist closing; training split): without the pose residual stage 2
    ended 0.88 mm and PCA 1.27 mm above the start here (docs/benchmarks.md). The start is
    the initial IK of the ``fast`` preset: 4.07 mm here with its 6 sweeps from the
    neighbours (``FitConfig.init_ik_sweeps``), 3.96 with the IK's own warm starts; every
    row that fits pose ends below it (3.84-4.02)."""
    from handmotion.hand import load_hand_model

    folder = _leap(shared_data)
    model = load_hand_model("openhand", side="right")
    seqs = rm.real_sequences(folder, ["grab__right_12"], sim=rm.EXACT, max_seconds=1.5)
    init = rm.evaluate_rows(seqs, ["per-frame"], model, preset="fast")["per-frame"]["metrics"]["PA-MPJPE"]
    assert init < 4.2
    got = rm.evaluate_rows(seqs, list(rm.POSE_FIT_ROWS), model, preset="fast")
    for row in rm.POSE_FIT_ROWS:
        assert got[row]["metrics"]["PA-MPJPE"] <= init + 0.5, (row, got[row]["metrics"]["PA-MPJPE"], init)


def test_prior_gaps_row_differs_from_stage_2_only_in_the_gaps(shared_data):
    """The row of the prior's own gap pose is stage 2 with ``gap_pose="fitted"``: the same
    joints on every frame with evidence, other joints inside the gap."""
    from handmotion.hand import load_hand_model

    model = load_hand_model("openhand", side="right")
    seq = rm.real_sequences(_leap(shared_data), ["pinch__right_31"], sim=rm.DetectorSim(), max_seconds=2.0)[0]
    assert seq.gap.any()
    slerped, _ = rm.predict("hmp", seq, model, "fast", {})
    decoded, _ = rm.predict(rm.PRIOR_GAPS_ROW, seq, model, "fast", {})
    gap = torch.as_tensor(seq.gap)
    assert torch.allclose(slerped[~gap], decoded[~gap], atol=1e-6)
    assert (slerped[gap] - decoded[gap]).abs().max() > 1e-4
