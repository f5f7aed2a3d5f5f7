"""Hand motion metrics: joint and vertex errors in millimetres on inputs in metres.

The definitions follow HMP's evaluation (Duran et al., WACV 2024, and the facts read
from its public code):

- ``mpjpe``: mean Euclidean joint error, no alignment.
- ``ra_mpjpe``: both skeletons translated per frame so that their root joint (default
  the wrist, OpenPose index 0) sits at the origin.
- ``pa_mpjpe``: the prediction moved onto the ground truth per frame by the
  least-squares similarity transform (Umeyama: scale, rotation, translation).
- ``ra_acc``: per joint, the norm of the difference between the second differences
  of root-aligned prediction and ground truth, in mm/frame^2 as HMP's code reports it
  (``fps=`` gives mm/s^2, the unit the paper's tables name).
- ``pa_mpvpe``, ``f_score``: on mesh vertices after a per-frame similarity alignment of
  the whole mesh (the HO-3D / FreiHAND protocol); F@5mm and F@15mm in [0, 1].

Shapes: predictions and ground truth are ``(..., T, J, 3)`` joints or ``(..., T, V, 3)``
vertices; leading dims are independent sequences. Ground truth may be missing:
``frame_mask (..., T)`` and ``joint_mask (..., T, J)`` (bool, True = ground truth
exists) are optional and combine with AND. Entries under a False mask may hold
anything, NaN included; they are excluded exactly.

Each metric returns ``(...)``: the mean over the valid entries of each sequence (NaN
for a sequence with none). ``evaluate_motion`` pools every valid entry of every
sequence into one number per metric, as benchmark tables do.
"""

from __future__ import annotations

import math

import torch

from handmotion.geometry.align import similarity_align
from handmotion.geometry.checks import check_shape
from handmotion.hand.joints import OPENPOSE_JOINT_NAMES

MM_PER_M = 1000.0
#: Default root of the root-aligned metrics: the wrist, in the OpenPose joint order.
WRIST = OPENPOSE_JOINT_NAMES.index("wrist")
#: A similarity transform (7 dof) fits two points exactly; frames need three to count.
MIN_PROCRUSTES_POINTS = 3
#: Thresholds of the F-scores HMP reports (F@5mm, F@15mm), metres.
F_SCORE_THRESHOLDS_M = (0.005, 0.015)
#: Pairwise distances computed per chunk of frames in ``f_score`` (elements).
_CDIST_CHUNK_ELEMENTS = 1 << 24


# ---------------------------------------------------------------- masks and reductions


def _validity(
    pred: torch.Tensor,
    gt: torch.Tensor,
    frame_mask: torch.Tensor | None,
    joint_mask: torch.Tensor | None,
    names: tuple[str, str],
    points: str = "J",
) -> torch.Tensor:
    """(..., T, J) bool: which entries have ground truth; ``points`` names the point axis in errors."""
    check_shape(pred, ("...", "T", points, 3), names[0])
    check_shape(gt, pred.shape, names[1])
    T, J = pred.shape[-3], pred.shape[-2]
    valid = torch.ones(pred.shape[:-1], dtype=torch.bool, device=pred.device)
    for mask, expected, name in ((frame_mask, ("...", T), "frame_mask"), (joint_mask, ("...", T, J), "joint_mask")):
        if mask is None:
            continue
        check_shape(mask, expected, name)
        mask = torch.as_tensor(mask, device=pred.device).to(torch.bool)
        if name == "frame_mask":
            mask = mask[..., None]
        if torch.broadcast_shapes(valid.shape, mask.shape) != valid.shape:
            raise ValueError(f"{name}: shape {tuple(mask.shape)} does not broadcast to the points' {tuple(valid.shape)}")
        valid = valid & mask
    return valid


def _zero_invalid(points: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Replace entries without ground truth by zeros, so NaN there cannot leak into sums."""
    return torch.where(valid[..., None], points, torch.zeros((), dtype=points.dtype, device=points.device))


def _errors_mm(pred: torch.Tensor, gt: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """(..., N) Euclidean distances in mm, zero where invalid."""
    return MM_PER_M * torch.linalg.vector_norm(_zero_invalid(pred - gt, valid), dim=-1)


def _masked_mean(values: torch.Tensor, valid: torch.Tensor, dims: tuple[int, ...] | None) -> torch.Tensor:
    """Mean of ``values`` over ``valid`` entries along ``dims`` (all dims if None); NaN if none."""
    valid = valid.expand_as(values)
    kept = torch.where(valid, values, torch.zeros((), dtype=values.dtype, device=values.device))
    dims = tuple(range(values.dim())) if dims is None else dims
    count = valid.sum(dim=dims).to(values.dtype)
    total = kept.sum(dim=dims)
    return torch.where(count > 0, total / count.clamp(min=1), torch.full_like(total, math.nan))


def _root_aligned(points: torch.Tensor, valid: torch.Tensor, root: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Points relative to joint ``root`` of the same frame; frames without a root become invalid."""
    J = points.shape[-2]
    if not -J <= root < J:
        raise ValueError(f"root joint index {root} is out of range for {J} joints")
    return points - points[..., root : root + 1, :], valid & valid[..., root : root + 1]


# ---------------------------------------------------------------- per-entry terms


Terms = tuple[torch.Tensor, torch.Tensor]  # (per-entry values, per-entry validity)


def _ra_terms(pred: torch.Tensor, gt: torch.Tensor, valid: torch.Tensor, root: int) -> Terms:
    """(..., T, J) root-aligned joint errors in mm and their validity."""
    pred_ra, valid_ra = _root_aligned(_zero_invalid(pred, valid), valid, root)
    gt_ra, _ = _root_aligned(_zero_invalid(gt, valid), valid, root)
    return _errors_mm(pred_ra, gt_ra, valid_ra), valid_ra


def _pa_terms(pred: torch.Tensor, gt: torch.Tensor, valid: torch.Tensor) -> Terms:
    """(..., T, J) errors in mm after per-frame similarity alignment, and their validity."""
    valid = valid & (valid.sum(-1, keepdim=True) >= MIN_PROCRUSTES_POINTS)
    pred0, gt0 = _zero_invalid(pred, valid), _zero_invalid(gt, valid)
    return _errors_mm(similarity_align(pred0, gt0, mask=valid), gt0, valid), valid


def _acc_terms(pred: torch.Tensor, gt: torch.Tensor, valid: torch.Tensor, root: int | None, fps: float | None) -> Terms:
    """(..., T-2, J) acceleration errors (mm/frame^2, or mm/s^2 with ``fps``) at frames 1..T-2."""
    if fps is not None and not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    pred, gt = _zero_invalid(pred, valid), _zero_invalid(gt, valid)
    if root is not None:
        pred, _ = _root_aligned(pred, valid, root)
        gt, valid = _root_aligned(gt, valid, root)

    def second_difference(x: torch.Tensor) -> torch.Tensor:
        return x[..., 2:, :, :] - 2.0 * x[..., 1:-1, :, :] + x[..., :-2, :, :]

    valid_acc = valid[..., 2:, :] & valid[..., 1:-1, :] & valid[..., :-2, :]
    err = _errors_mm(second_difference(pred), second_difference(gt), valid_acc)
    return (err if fps is None else err * float(fps) ** 2), valid_acc


def _aligned_vertices(
    pred_verts: torch.Tensor, gt_verts: torch.Tensor, frame_mask: torch.Tensor | None
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per-frame similarity-aligned prediction, zeroed ground truth, and (..., T, V) validity."""
    valid = _validity(pred_verts, gt_verts, frame_mask, None, ("pred_verts", "gt_verts"), points="V")
    pred0, gt0 = _zero_invalid(pred_verts, valid), _zero_invalid(gt_verts, valid)
    return similarity_align(pred0, gt0, mask=valid), gt0, valid


def _nearest_distances(a: torch.Tensor, b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """For (..., V, 3) and (..., W, 3): distance from each point of ``a`` to the nearest of
    ``b`` (..., V) and from each of ``b`` to the nearest of ``a`` (..., W), chunked over
    the batch to bound memory; exact Euclidean distances (no matrix-product shortcut)."""
    batch, V, W = a.shape[:-2], a.shape[-2], b.shape[-2]
    a2, b2 = a.reshape(-1, V, 3), b.reshape(-1, W, 3)
    step = max(1, _CDIST_CHUNK_ELEMENTS // max(1, V * W))
    a_to_b, b_to_a = [a2.new_zeros(0, V)], [b2.new_zeros(0, W)]
    for i in range(0, a2.shape[0], step):
        d = torch.cdist(a2[i : i + step], b2[i : i + step], compute_mode="donot_use_mm_for_euclid_dist")
        a_to_b.append(d.amin(-1))
        b_to_a.append(d.amin(-2))
    return torch.cat(a_to_b).reshape(*batch, V), torch.cat(b_to_a).reshape(*batch, W)


def _f_scores(aligned: torch.Tensor, gt0: torch.Tensor, thresholds_m: tuple[float, ...]) -> torch.Tensor:
    """(len(thresholds), ..., T) F-scores of aligned (..., T, V, 3) against gt (..., T, V', 3)."""
    for th in thresholds_m:
        if not th > 0:
            raise ValueError(f"F-score threshold must be positive metres, got {th}")
    pred_to_gt, gt_to_pred = _nearest_distances(aligned, gt0)
    scores = []
    for th in thresholds_m:
        precision = (pred_to_gt < th).to(aligned.dtype).mean(-1)
        recall = (gt_to_pred < th).to(aligned.dtype).mean(-1)
        denom = precision + recall
        scores.append(torch.where(denom > 0, 2.0 * precision * recall / denom.clamp(min=1e-12), torch.zeros_like(denom)))
    return torch.stack(scores)


# ---------------------------------------------------------------- public metrics


def mpjpe(
    pred_joints: torch.Tensor,
    gt_joints: torch.Tensor,
    frame_mask: torch.Tensor | None = None,
    joint_mask: torch.Tensor | None = None,
) -> torch.Tensor:
    """(..., T, J, 3) metres -> (...) mean per-joint position error in mm, no alignment."""
    valid = _validity(pred_joints, gt_joints, frame_mask, joint_mask, ("pred_joints", "gt_joints"))
    return _masked_mean(_errors_mm(pred_joints, gt_joints, valid), valid, (-2, -1))


def ra_mpjpe(
    pred_joints: torch.Tensor,
    gt_joints: torch.Tensor,
    frame_mask: torch.Tensor | None = None,
    joint_mask: torch.Tensor | None = None,
    root: int = WRIST,
) -> torch.Tensor:
    """(..., T, J, 3) metres -> (...) root-aligned MPJPE in mm: each frame of both
    skeletons translated so that joint ``root`` is at the origin (the root then counts
    with error 0, as in HMP). Frames whose root has no ground truth are excluded."""
    valid = _validity(pred_joints, gt_joints, frame_mask, joint_mask, ("pred_joints", "gt_joints"))
    return _masked_mean(*_ra_terms(pred_joints, gt_joints, valid, root), (-2, -1))


def pa_mpjpe(
    pred_joints: torch.Tensor,
    gt_joints: torch.Tensor,
    frame_mask: torch.Tensor | None = None,
    joint_mask: torch.Tensor | None = None,
) -> torch.Tensor:
    """(..., T, J, 3) metres -> (...) Procrustes-aligned MPJPE in mm: each predicted frame
    moved onto the ground truth by the similarity fitted on its valid joints. Frames with
    fewer than ``MIN_PROCRUSTES_POINTS`` valid joints are excluded."""
    valid = _validity(pred_joints, gt_joints, frame_mask, joint_mask, ("pred_joints", "gt_joints"))
    return _masked_mean(*_pa_terms(pred_joints, gt_joints, valid), (-2, -1))


def ra_acc(
    pred_joints: torch.Tensor,
    gt_joints: torch.Tensor,
    frame_mask: torch.Tensor | None = None,
    joint_mask: torch.Tensor | None = None,
    root: int | None = WRIST,
    fps: float | None = None,
) -> torch.Tensor:
    """(..., T, J, 3) metres -> (...) acceleration error: mean over joints and frames of
    ``|a_pred - a_gt|`` with ``a[t] = x[t+1] - 2 x[t] + x[t-1]`` of root-aligned positions
    (``root=None``: no alignment). Unit mm/frame^2 (HMP's code), or mm/s^2 with ``fps``
    (frames per second). An acceleration counts only where frames t-1, t, t+1 all have
    ground truth for that joint (and the root); sequences shorter than 3 frames give NaN."""
    valid = _validity(pred_joints, gt_joints, frame_mask, joint_mask, ("pred_joints", "gt_joints"))
    return _masked_mean(*_acc_terms(pred_joints, gt_joints, valid, root, fps), (-2, -1))


def pa_mpvpe(pred_verts: torch.Tensor, gt_verts: torch.Tensor, frame_mask: torch.Tensor | None = None) -> torch.Tensor:
    """(..., T, V, 3) metres, same topology -> (...) mean per-vertex error in mm after a
    per-frame similarity alignment of the predicted mesh onto the ground truth."""
    aligned, gt0, valid = _aligned_vertices(pred_verts, gt_verts, frame_mask)
    return _masked_mean(_errors_mm(aligned, gt0, valid), valid, (-2, -1))


def f_score(
    pred_verts: torch.Tensor, gt_verts: torch.Tensor, threshold_m: float, frame_mask: torch.Tensor | None = None
) -> torch.Tensor:
    """(..., T, V, 3) metres -> (...) F-score in [0, 1] at ``threshold_m`` metres, averaged
    over frames, after per-frame similarity alignment. Precision: fraction of predicted
    vertices closer than the threshold to the nearest ground-truth vertex; recall: the
    reverse; F = 2PR / (P + R) (0 where both are 0)."""
    aligned, gt0, valid = _aligned_vertices(pred_verts, gt_verts, frame_mask)
    return _masked_mean(_f_scores(aligned, gt0, (threshold_m,))[0], valid[..., 0], (-1,))


def evaluate_motion(
    pred_joints: torch.Tensor,
    gt_joints: torch.Tensor,
    pred_verts: torch.Tensor | None = None,
    gt_verts: torch.Tensor | None = None,
    mask: torch.Tensor | None = None,
    fps: float | None = None,
    joint_mask: torch.Tensor | None = None,
    root: int = WRIST,
) -> dict[str, float]:
    """All metrics of one evaluation, pooled over every valid entry of every sequence.

    Args:
        pred_joints, gt_joints: (..., T, J, 3) metres.
        pred_verts, gt_verts: optional (..., T, V, 3) metres, same frames; both or neither.
        mask: optional (..., T) frames with ground truth (applies to joints and vertices).
        fps: frames per second; given, RA-ACC is in mm/s^2, else mm/frame^2.
        joint_mask: optional (..., T, J) joints with ground truth.
        root: root joint index of the root-aligned metrics (default the wrist).

    Returns:
        ``{"MPJPE", "PA-MPJPE", "RA-MPJPE", "RA-ACC"}`` in mm (mm/frame^2 or mm/s^2 for
        RA-ACC) and, with vertices, ``"PA-MPVPE"`` (mm), ``"F@5"`` and ``"F@15"`` (in
        [0, 1]). NaN where no entry is valid.
    """
    valid = _validity(pred_joints, gt_joints, mask, joint_mask, ("pred_joints", "gt_joints"))
    results = {
        "MPJPE": _masked_mean(_errors_mm(pred_joints, gt_joints, valid), valid, None),
        "PA-MPJPE": _masked_mean(*_pa_terms(pred_joints, gt_joints, valid), None),
        "RA-MPJPE": _masked_mean(*_ra_terms(pred_joints, gt_joints, valid, root), None),
        "RA-ACC": _masked_mean(*_acc_terms(pred_joints, gt_joints, valid, root, fps), None),
    }
    if (pred_verts is None) != (gt_verts is None):
        raise ValueError("pass both pred_verts and gt_verts, or neither")
    if pred_verts is not None:
        if pred_verts.shape[:-2] != pred_joints.shape[:-2]:
            raise ValueError(
                f"pred_verts: expected the joints' batch and frames {tuple(pred_joints.shape[:-2])}, "
                f"got shape {tuple(pred_verts.shape)}"
            )
        aligned, gt0, valid_v = _aligned_vertices(pred_verts, gt_verts, mask)
        f5, f15 = _f_scores(aligned, gt0, F_SCORE_THRESHOLDS_M)
        results["PA-MPVPE"] = _masked_mean(_errors_mm(aligned, gt0, valid_v), valid_v, None)
        results["F@5"] = _masked_mean(f5, valid_v[..., 0], None)
        results["F@15"] = _masked_mean(f15, valid_v[..., 0], None)
    return {key: float(value) for key, value in results.items()}


def finite_or_none(metrics: dict[str, float]) -> dict[str, float | None]:
    """``metrics`` for JSON: each finite float as a Python float, NaN, inf and anything
    that is not a float (no entry evaluated, e.g. no gap) as None; units unchanged."""
    return {k: (float(v) if isinstance(v, float) and math.isfinite(v) else None) for k, v in metrics.items()}
