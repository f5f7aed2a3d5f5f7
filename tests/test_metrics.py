"""Evaluation metrics on hand-computed cases (handmotion.evaluate.metrics)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from handmotion.evaluate import evaluate_motion, f_score, mpjpe, pa_mpjpe, pa_mpvpe, ra_acc, ra_mpjpe
from handmotion.evaluate.metrics import finite_or_none
from handmotion.geometry import apply_similarity, axis_angle_to_rotmat, similarity_align

F64 = torch.float64
T, J = 10, 21


def random_motion(batch: tuple[int, ...] = (), frames: int = T, points: int = J, seed: int = 0) -> torch.Tensor:
    """(..., frames, points, 3) hand-sized positions in metres (about 10 cm across)."""
    g = torch.Generator().manual_seed(seed)
    return 0.05 * torch.randn(*batch, frames, points, 3, generator=g, dtype=F64) + torch.tensor([0.0, 0.0, 0.5], dtype=F64)


def grid_vertices(n: int = 4, spacing_m: float = 0.1) -> torch.Tensor:
    """(n^3, 3) points on a cubic grid: every vertex is ``spacing_m`` from its neighbours."""
    r = torch.arange(n, dtype=F64) * spacing_m
    return torch.stack(torch.meshgrid(r, r, r, indexing="ij"), dim=-1).reshape(-1, 3)


# ---------------------------------------------------------------- joint errors


def test_constant_offset():
    gt = random_motion()
    pred = gt + torch.tensor([0.003, -0.004, 0.0], dtype=F64)  # 5 mm everywhere
    assert mpjpe(pred, gt).item() == pytest.approx(5.0, abs=1e-9)
    assert ra_mpjpe(pred, gt).item() == pytest.approx(0.0, abs=1e-9)
    assert pa_mpjpe(pred, gt).item() == pytest.approx(0.0, abs=1e-9)
    assert ra_acc(pred, gt).item() == pytest.approx(0.0, abs=1e-9)
    assert ra_acc(pred, gt, root=None).item() == pytest.approx(0.0, abs=1e-9)


def test_mpjpe_is_mean_of_per_joint_norms():
    gt = torch.zeros(2, 3, 3, dtype=F64)
    pred = gt.clone()
    pred[0, 0] = torch.tensor([0.003, 0.004, 0.0], dtype=F64)  # 5 mm
    pred[1, 2] = torch.tensor([0.0, 0.0, -0.012], dtype=F64)  # 12 mm
    assert mpjpe(pred, gt).item() == pytest.approx((5.0 + 12.0) / 6.0, abs=1e-12)


def test_ra_mpjpe_translates_by_root_only():
    gt = random_motion(seed=1)
    pred = gt.clone()
    pred[..., 5, :] += torch.tensor([0.0, 0.021, 0.0], dtype=F64)  # one joint 21 mm off
    pred = pred + torch.tensor([0.1, 0.2, 0.3], dtype=F64)  # and a global shift
    assert ra_mpjpe(pred, gt).item() == pytest.approx(21.0 / J, abs=1e-9)
    # with the displaced joint as root, every other joint is 21 mm off
    assert ra_mpjpe(pred, gt, root=5).item() == pytest.approx(21.0 * (J - 1) / J, abs=1e-9)


def test_similarity_copy_has_zero_pa_mpjpe():
    gt = random_motion(seed=2)
    g = torch.Generator().manual_seed(3)
    R = axis_angle_to_rotmat(torch.randn(T, 3, generator=g, dtype=F64))  # a different rotation per frame
    scale = 0.7 + torch.rand(T, generator=g, dtype=F64)
    pred = apply_similarity(gt, scale, R, torch.randn(T, 3, generator=g, dtype=F64))
    assert pa_mpjpe(pred, gt).item() == pytest.approx(0.0, abs=1e-9)
    assert mpjpe(pred, gt).item() > 10.0
    # a uniformly scaled copy about the wrist: RA-MPJPE is the scaled distance to the wrist
    scaled = gt[..., :1, :] + 1.1 * (gt - gt[..., :1, :])
    assert pa_mpjpe(scaled, gt).item() == pytest.approx(0.0, abs=1e-9)
    expected = (0.1 * 1000.0 * torch.linalg.vector_norm(gt - gt[..., :1, :], dim=-1)).mean().item()
    assert ra_mpjpe(scaled, gt).item() == pytest.approx(expected, rel=1e-12)


def test_pa_mpjpe_matches_explicit_alignment():
    gt = random_motion(seed=4)
    pred = gt + 0.01 * torch.randn(gt.shape, generator=torch.Generator().manual_seed(5), dtype=F64)
    aligned = similarity_align(pred, gt)
    expected = 1000.0 * torch.linalg.vector_norm(aligned - gt, dim=-1).mean()
    assert pa_mpjpe(pred, gt).item() == pytest.approx(expected.item(), rel=1e-12)
    assert pa_mpjpe(pred, gt).item() < mpjpe(pred, gt).item()


# ---------------------------------------------------------------- acceleration


def test_known_constant_acceleration():
    """Non-root joints accelerate at a = 2 mm/frame^2 along x while the ground truth is
    still: the second difference is a at every frame, the wrist's error is 0."""
    gt = random_motion(seed=6)
    t = torch.arange(T, dtype=F64)
    a_m = 0.002
    pred = gt.clone()
    pred[:, 1:, 0] += 0.5 * a_m * t[:, None] ** 2
    assert ra_acc(pred, gt).item() == pytest.approx(2.0 * (J - 1) / J, abs=1e-9)
    assert ra_acc(pred, gt, root=None).item() == pytest.approx(2.0 * (J - 1) / J, abs=1e-9)
    assert ra_acc(pred, gt, fps=30.0).item() == pytest.approx(2.0 * (J - 1) / J * 900.0, abs=1e-6)
    # the whole hand accelerating together is removed by root alignment, not without it
    pred_all = gt + 0.5 * a_m * (t[:, None, None] ** 2) * torch.tensor([0.0, 1.0, 0.0], dtype=F64)
    assert ra_acc(pred_all, gt).item() == pytest.approx(0.0, abs=1e-9)
    assert ra_acc(pred_all, gt, root=None).item() == pytest.approx(2.0, abs=1e-9)


def test_constant_velocity_has_zero_acceleration_error():
    gt = random_motion(seed=7)
    t = torch.arange(T, dtype=F64)[:, None, None]
    pred = gt + 0.01 * t * torch.linspace(-1, 1, J, dtype=F64)[None, :, None]
    assert ra_acc(pred, gt).item() == pytest.approx(0.0, abs=1e-9)
    assert ra_mpjpe(pred, gt).item() > 1.0


def test_acceleration_counts_only_frames_with_three_valid_neighbours():
    gt = torch.zeros(T, 2, 3, dtype=F64)
    pred = gt.clone()
    # joint 1 position p[t] = t^3 mm along x: second difference at t is 6 t mm
    t = torch.arange(T, dtype=F64)
    pred[:, 1, 0] = 1e-3 * t**3
    full = ra_acc(pred, gt, root=0).item()
    assert full == pytest.approx(sum(6.0 * k for k in range(1, T - 1)) / (T - 2) / 2, abs=1e-9)
    mask = torch.ones(T, dtype=torch.bool)
    mask[5] = False
    gt_nan = gt.clone()
    gt_nan[5] = math.nan
    kept = [k for k in range(1, T - 1) if k not in (4, 5, 6)]
    expected = sum(6.0 * k for k in kept) / len(kept) / 2
    assert ra_acc(pred, gt_nan, frame_mask=mask, root=0).item() == pytest.approx(expected, abs=1e-9)


def test_acceleration_of_too_short_sequence_is_nan():
    gt = random_motion(frames=2)
    assert math.isnan(ra_acc(gt, gt).item())


# ---------------------------------------------------------------- masks


def test_masked_frames_are_excluded_exactly():
    gt = random_motion(seed=8)
    pred = gt + 0.01 * torch.randn(gt.shape, generator=torch.Generator().manual_seed(9), dtype=F64)
    mask = torch.tensor([True, True, False, True, False, False, True, True, True, True])
    gt_missing = torch.where(mask[:, None, None], gt, torch.full_like(gt, math.nan))
    pred_garbage = torch.where(mask[:, None, None], pred, torch.full_like(pred, 1e6))
    for metric in (mpjpe, ra_mpjpe, pa_mpjpe):
        masked = metric(pred_garbage, gt_missing, frame_mask=mask).item()
        assert masked == pytest.approx(metric(pred[mask], gt[mask]).item(), rel=1e-12)
    assert math.isfinite(ra_acc(pred_garbage, gt_missing, frame_mask=mask).item())


def test_joint_mask_excludes_entries_and_root_frames():
    gt = random_motion(seed=10)
    pred = gt.clone()
    pred[:, 3] += torch.tensor([0.0, 0.0, 0.05], dtype=F64)  # joint 3 is 50 mm off in every frame
    joint_mask = torch.ones(T, J, dtype=torch.bool)
    joint_mask[:, 3] = False
    assert mpjpe(pred, gt).item() == pytest.approx(50.0 / J, abs=1e-9)
    assert mpjpe(pred, gt, joint_mask=joint_mask).item() == pytest.approx(0.0, abs=1e-12)
    assert pa_mpjpe(pred, gt, joint_mask=joint_mask).item() == pytest.approx(0.0, abs=1e-9)
    # a frame whose wrist has no ground truth cannot be root aligned: it drops out entirely
    pred2 = gt.clone()
    pred2[0, 1:] += 0.01
    root_mask = torch.ones(T, J, dtype=torch.bool)
    root_mask[0, 0] = False
    assert ra_mpjpe(pred2, gt).item() > 0
    assert ra_mpjpe(pred2, gt, joint_mask=root_mask).item() == pytest.approx(0.0, abs=1e-12)


def test_pa_mpjpe_ignores_masked_outliers_and_sparse_frames():
    gt = random_motion(seed=11)
    g = torch.Generator().manual_seed(12)
    R = axis_angle_to_rotmat(torch.randn(3, generator=g, dtype=F64))
    pred = apply_similarity(gt, torch.tensor(1.3, dtype=F64), R, torch.randn(3, generator=g, dtype=F64))
    joint_mask = torch.ones(T, J, dtype=torch.bool)
    pred[:, :4] += 0.5  # outliers on four joints...
    joint_mask[:, :4] = False  # ...without ground truth
    pred[0] += torch.randn(J, 3, generator=g, dtype=F64)  # frame 0 garbage but with only 2 valid joints
    joint_mask[0, 2:] = False
    assert pa_mpjpe(pred, gt, joint_mask=joint_mask).item() == pytest.approx(0.0, abs=1e-9)


def test_all_masked_gives_nan():
    gt = random_motion()
    mask = torch.zeros(T, dtype=torch.bool)
    assert math.isnan(mpjpe(gt, gt, frame_mask=mask).item())
    assert math.isnan(pa_mpjpe(gt, gt, frame_mask=mask).item())


# ---------------------------------------------------------------- batches and dtypes


def test_batched_sequences_are_independent():
    gt = random_motion((2, 3), seed=13)
    offsets_mm = torch.arange(6, dtype=F64).reshape(2, 3) + 1.0
    pred = gt + (offsets_mm / 1000.0)[..., None, None, None] * torch.tensor([1.0, 0.0, 0.0], dtype=F64)
    out = mpjpe(pred, gt)
    assert out.shape == (2, 3)
    torch.testing.assert_close(out, offsets_mm, atol=1e-9, rtol=0)
    assert ra_mpjpe(pred, gt).shape == (2, 3)
    assert pa_mpjpe(pred, gt).shape == (2, 3)
    assert ra_acc(pred, gt).shape == (2, 3)
    # a (T,) frame mask broadcasts over the batch
    mask = torch.ones(T, dtype=torch.bool)
    mask[0] = False
    torch.testing.assert_close(mpjpe(pred, gt, frame_mask=mask), offsets_mm, atol=1e-9, rtol=0)


def test_float32_inputs():
    gt = random_motion().float()
    pred = gt + 0.005
    out = mpjpe(pred, gt)
    assert out.dtype == torch.float32
    assert out.item() == pytest.approx(5.0 * math.sqrt(3), rel=1e-4)


# ---------------------------------------------------------------- vertices


def test_pa_mpvpe_of_similarity_copy_and_of_known_noise():
    gt = random_motion(frames=4, points=50, seed=14)
    g = torch.Generator().manual_seed(15)
    R = axis_angle_to_rotmat(torch.randn(4, 3, generator=g, dtype=F64))
    pred = apply_similarity(gt, torch.full((4,), 0.8, dtype=F64), R, torch.randn(4, 3, generator=g, dtype=F64))
    assert pa_mpvpe(pred, gt).item() == pytest.approx(0.0, abs=1e-9)
    noisy = gt + 0.002 * torch.randn(gt.shape, generator=g, dtype=F64)
    expected = 1000.0 * torch.linalg.vector_norm(similarity_align(noisy, gt) - gt, dim=-1).mean()
    assert pa_mpvpe(noisy, gt).item() == pytest.approx(expected.item(), rel=1e-12)


def test_f_score_identical_and_aligned_meshes_are_one():
    verts = random_motion(frames=3, points=200, seed=16)
    assert f_score(verts, verts, 0.005).item() == pytest.approx(1.0)
    R = axis_angle_to_rotmat(torch.tensor([0.3, 0.2, -1.0], dtype=F64))
    moved = apply_similarity(verts, torch.tensor(1.2, dtype=F64), R, torch.tensor([0.3, 0.0, 0.1], dtype=F64))
    assert f_score(moved, verts, 0.005).item() == pytest.approx(1.0)


def test_f_score_zero_when_every_vertex_is_displaced_beyond_threshold():
    """Grid vertices 10 cm apart, each present twice; the prediction moves the two copies
    2 cm in opposite random directions. The displacements cancel in the centroid c and the
    cross-covariance, so the best similarity has R = I, keeps c and shrinks by
    s = var / (var + (2 cm)^2): every predicted vertex stays about 2 cm from its ground
    truth and 7 cm or more from any other vertex."""
    grid = grid_vertices()
    g = torch.Generator().manual_seed(17)
    d = 0.02 * torch.nn.functional.normalize(torch.randn(grid.shape, generator=g, dtype=F64), dim=-1)
    gt = torch.cat([grid, grid])[None]  # (1, 128, 3)
    pred = torch.cat([grid + d, grid - d])[None]
    assert f_score(pred, gt, 0.005).item() == 0.0
    assert f_score(pred, gt, 0.015).item() == 0.0
    assert f_score(pred, gt, 0.03).item() == 1.0
    centred = gt[0] - gt[0].mean(0)
    var = (centred**2).sum(-1).mean()
    scale = var / (var + 0.02**2)
    expected_m = (scale * (pred[0] - gt[0]) - (1 - scale) * centred).norm(dim=-1).mean()
    assert pa_mpvpe(pred, gt).item() == pytest.approx(1000.0 * expected_m.item(), abs=1e-9)


def test_f_score_matches_brute_force_definition():
    gt = random_motion(frames=2, points=60, seed=18)
    pred = gt + 0.006 * torch.randn(gt.shape, generator=torch.Generator().manual_seed(19), dtype=F64)
    aligned = similarity_align(pred, gt)
    for th in (0.005, 0.015):
        scores = []
        for f in range(2):
            p = sum(min(float((a - b).norm()) for b in gt[f]) < th for a in aligned[f]) / 60
            r = sum(min(float((a - b).norm()) for a in aligned[f]) < th for b in gt[f]) / 60
            scores.append(0.0 if p + r == 0 else 2 * p * r / (p + r))
        assert f_score(pred, gt, th).item() == pytest.approx(sum(scores) / 2, abs=1e-12)
        assert 0.0 < sum(scores) / 2 < 1.0


def test_f_score_masked_frames_and_batches():
    gt = random_motion((2,), frames=4, points=30, seed=20)
    pred = gt.clone()
    pred[:, 1] = grid_vertices(n=4)[:30] * 10.0  # frame 1 nonsense
    mask = torch.tensor([True, False, True, True])
    out = f_score(pred, gt, 0.005, frame_mask=mask)
    assert out.shape == (2,)
    torch.testing.assert_close(out, torch.ones(2, dtype=F64))
    assert (f_score(pred, gt, 0.005) < 1.0).all()


# ---------------------------------------------------------------- evaluate_motion


def test_evaluate_motion_keys_and_values():
    gt = random_motion(seed=21)
    pred = gt + 0.004 * torch.randn(gt.shape, generator=torch.Generator().manual_seed(22), dtype=F64)
    gt_verts = random_motion(points=100, seed=23)
    pred_verts = gt_verts + 0.003 * torch.randn(gt_verts.shape, generator=torch.Generator().manual_seed(24), dtype=F64)
    res = evaluate_motion(pred, gt, pred_verts, gt_verts, fps=30.0)
    assert set(res) == {"MPJPE", "PA-MPJPE", "RA-MPJPE", "RA-ACC", "PA-MPVPE", "F@5", "F@15"}
    assert all(isinstance(v, float) for v in res.values())
    assert res["MPJPE"] == pytest.approx(mpjpe(pred, gt).item(), rel=1e-12)
    assert res["PA-MPJPE"] == pytest.approx(pa_mpjpe(pred, gt).item(), rel=1e-12)
    assert res["RA-MPJPE"] == pytest.approx(ra_mpjpe(pred, gt).item(), rel=1e-12)
    assert res["RA-ACC"] == pytest.approx(ra_acc(pred, gt, fps=30.0).item(), rel=1e-12)
    assert res["PA-MPVPE"] == pytest.approx(pa_mpvpe(pred_verts, gt_verts).item(), rel=1e-12)
    assert res["F@5"] == pytest.approx(f_score(pred_verts, gt_verts, 0.005).item(), rel=1e-12)
    assert res["F@15"] == pytest.approx(f_score(pred_verts, gt_verts, 0.015).item(), rel=1e-12)
    assert 0.0 <= res["F@5"] <= res["F@15"] <= 1.0
    assert set(evaluate_motion(pred, gt)) == {"MPJPE", "PA-MPJPE", "RA-MPJPE", "RA-ACC"}


def test_evaluate_motion_pools_valid_entries_over_sequences():
    gt = random_motion((2,), seed=25)
    pred = gt.clone()
    pred[0] += torch.tensor([0.002, 0.0, 0.0], dtype=F64)  # sequence 0: 2 mm, all 10 frames valid
    pred[1] += torch.tensor([0.0, 0.008, 0.0], dtype=F64)  # sequence 1: 8 mm, 5 frames valid
    mask = torch.ones(2, T, dtype=torch.bool)
    mask[1, 5:] = False
    res = evaluate_motion(pred, gt, mask=mask)
    assert res["MPJPE"] == pytest.approx((2.0 * 10 + 8.0 * 5) / 15, abs=1e-9)
    torch.testing.assert_close(mpjpe(pred, gt, frame_mask=mask), torch.tensor([2.0, 8.0], dtype=F64), atol=1e-9, rtol=0)


def test_input_errors():
    gt = random_motion()
    with pytest.raises(ValueError, match="gt_joints"):
        mpjpe(gt, gt[:-1])
    with pytest.raises(ValueError, match="pred_joints"):
        mpjpe(gt[..., :2], gt[..., :2])
    with pytest.raises(ValueError, match="frame_mask"):
        mpjpe(gt, gt, frame_mask=torch.ones(T + 1, dtype=torch.bool))
    with pytest.raises(ValueError, match="joint_mask"):
        mpjpe(gt, gt, joint_mask=torch.ones(T, J - 1, dtype=torch.bool))
    with pytest.raises(ValueError, match="frame_mask"):
        mpjpe(gt, gt, frame_mask=torch.ones(3, T, dtype=torch.bool))  # would add a batch dim
    with pytest.raises(ValueError, match="root joint index 21"):
        ra_mpjpe(gt, gt, root=21)
    with pytest.raises(ValueError, match="fps"):
        ra_acc(gt, gt, fps=0.0)
    with pytest.raises(ValueError, match="threshold"):
        f_score(gt, gt, -0.005)
    with pytest.raises(ValueError, match="both pred_verts and gt_verts"):
        evaluate_motion(gt, gt, pred_verts=gt)
    with pytest.raises(ValueError, match="pred_verts"):
        evaluate_motion(gt, gt, pred_verts=gt[:-1], gt_verts=gt[:-1])


# ---------------------------------------------------------------- real motion


def test_metrics_of_known_noise_on_real_leap_tracks(shared_data):
    """Isotropic noise of sigma per axis on real hand tracks: the joint error's mean is
    sigma * 2 sqrt(2/pi) (chi, 3 dof); root alignment doubles the variance of the 20
    non-root joints (x sqrt 2, root error 0); a second difference of white noise has
    6 sigma^2 variance per axis (x sqrt 6 on top)."""
    files = sorted((shared_data / "real_motion" / "leap").glob("*.npz"))[:4]
    if not files:
        pytest.skip(f"no Leap tracks under {shared_data / 'real_motion' / 'leap'}")
    sigma_m = 0.005
    g = torch.Generator().manual_seed(26)
    gt = [torch.as_tensor(np.load(f)["joints"], dtype=F64) for f in files]
    pred = [x + sigma_m * torch.randn(x.shape, generator=g, dtype=F64) for x in gt]
    # joint 0 of these files is the palm centre, not the wrist: as a root it serves all the same
    frames = [x.shape[0] for x in gt]
    per_track = [evaluate_motion(p, t) for p, t in zip(pred, gt)]
    pooled = {k: sum(r[k] * n for r, n in zip(per_track, frames)) / sum(frames) for k in per_track[0]}
    chi_mean_mm = 1000.0 * sigma_m * 2.0 * math.sqrt(2.0 / math.pi)
    assert pooled["MPJPE"] == pytest.approx(chi_mean_mm, rel=0.02)
    assert pooled["RA-MPJPE"] == pytest.approx(math.sqrt(2.0) * chi_mean_mm * 20 / 21, rel=0.02)
    assert pooled["RA-ACC"] == pytest.approx(math.sqrt(12.0) * chi_mean_mm * 20 / 21, rel=0.02)
    assert pooled["PA-MPJPE"] < pooled["MPJPE"]


def test_finite_or_none_keeps_finite_floats_for_json():
    out = finite_or_none({"a": 1.5, "b": float("nan"), "c": np.float64(2.0), "d": math.inf, "e": None})
    assert out == {"a": 1.5, "b": None, "c": 2.0, "d": None, "e": None}
    assert type(out["c"]) is float
