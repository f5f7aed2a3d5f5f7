"""Hand tracking: duplicate suppression, linking detections into tracks, handedness.

Pure functions on per-frame lists of :class:`HandDetection`, so they are tested
without a detector.

- ``suppress_duplicates``: two detections of one hand in one frame (their keypoints
  nearly coincide) -> keep the one with the higher handedness score.
- ``link_tracks``: frame-to-frame assignment (Hungarian, scipy) of detections to
  short tracklets by keypoint-centroid distance in units of hand size (from the last
  position or a constant-velocity prediction), gated; then one assignment of tracklet
  ends to later starts (Hungarian) that bridges gaps up to ``max_gap_s`` seconds where
  one hand could have moved so (speed, handedness labels, never more than
  ``max_hands`` hands in a frame); then outlier runs (a few detections that jump
  away and back) are dropped.
- ``decide_side``: one handedness per track from a vote over its frames of the
  detector's labels (weighted by score) plus the chirality of the 3D landmarks,
  so per-frame label swaps do not split or flip a track.

Chirality (``chirality_score``). With a = index1 - wrist and b = pinky1 - wrist,
n = a x b is perpendicular to the palm. In a right hand (built-in model: fingers
along -x, palm facing -y, thumb on +z) index1 ~ (-0.09, 0, +0.02), pinky1 ~
(-0.08, 0, -0.03), so n ~ (0, -0.004, 0) points out of the palm. A mirror image
reverses the cross product relative to the hand (for M = diag(-1, 1, 1):
Ma x Mb = -M(a x b)), so in a left hand n points out of the back of the hand.
Fingers flex towards the palm and the thumb sits in front of it, so the distal
joints lie on the side n points to exactly when the hand is a right hand: the
mean signed distance of those joints from the palm plane along n (in units of
the wrist-to-middle1 length) is positive for right hands, negative for left,
near zero for a flat hand (no evidence). It needs 3D points in a right-handed
frame (MediaPipe's world landmarks: x right, y down, z away from the camera);
2D keypoints alone cannot tell a right palm from a left back.
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment

from handmotion.constants import MAX_GAP_S
from handmotion.hand.joints import FINGERS, OPENPOSE_JOINT_NAMES
from handmotion.observe.detection import MIN_HAND_SCALE_PX, HandDetection

_J = {name: i for i, name in enumerate(OPENPOSE_JOINT_NAMES)}
#: Joints off the palm plane on the palm side in a flexed or resting hand: the thumb
#: beyond its CMC and the PIP, DIP and tip of the other fingers.
_DISTAL = [_J[n] for n in ("thumb2", "thumb3", "thumb_tip",
                           *(f"{finger}{k}" for finger in FINGERS[1:] for k in ("2", "3", "_tip")))]
#: Chirality scores of this size (fraction of the palm length) count as full evidence.
CHIRALITY_SCALE = 0.1
#: Fastest plausible hand motion across a detection gap, hand sizes per second (signing
#: hands on the shared ASL clips reach about 17).
MAX_HAND_SPEED = 20.0
#: The frame-to-frame pass links across gaps up to this long (seconds); longer gaps are
#: left to the stitching pass, which weighs all tracklets at once.
LINK_GAP_S = 0.1
#: Weight of the handedness-label disagreement in the frame-to-frame cost.
SIDE_COST = 0.3
#: The frame-to-frame pass compares a detection's label with this many of the tracklet's last ones.
SIDE_MEMORY = 10
#: Tracklets whose summed side votes reach this size on opposite sides are never stitched (``_sides_contradict``).
SIDE_EVIDENCE = 2.0
#: Weight of the gap between two tracklets' mean P(right) when ranking stitches.
STITCH_SIDE_COST = 1.0
#: An outlier run sits this many hand sizes off the track's line, for at most
#: ``OUTLIER_MAX_FRAMES`` consecutive detections.
OUTLIER_JUMP = 1.0
OUTLIER_MAX_FRAMES = 4
#: Tracks shorter than this many frames are reported and skipped, not fitted.
MIN_FIT_FRAMES = 8


@dataclasses.dataclass(frozen=True, eq=False)
class Track:
    """Detections of one hand: ``frame_indices`` (increasing) and the detection in each;
    ``rejected_frames``: frames whose detection was dropped as an outlier."""

    track_id: int
    frame_indices: tuple[int, ...]
    detections: tuple[HandDetection, ...]
    rejected_frames: tuple[int, ...] = ()

    @property
    def first_frame(self) -> int:
        return self.frame_indices[0]

    @property
    def last_frame(self) -> int:
        return self.frame_indices[-1]


@dataclasses.dataclass(frozen=True)
class SideDecision:
    """A track's handedness and the evidence for it: ``label_vote`` and ``geometry_vote``
    in [-1, 1] (positive = right) and their weighted sum ``total``."""

    side: str
    label_vote: float
    geometry_vote: float | None
    total: float
    n_label_flips: int

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def keypoint_distance(a: HandDetection, b: HandDetection) -> float:
    """Mean distance between corresponding keypoints over the larger hand size (dimensionless)."""
    d = np.linalg.norm(a.keypoints2d_px - b.keypoints2d_px, axis=-1).mean()
    return float(d / max(a.scale_px, b.scale_px, MIN_HAND_SCALE_PX))


#: Two detections of one image closer than this (mean keypoint distance / hand size) are one hand.
DUPLICATE_DISTANCE = 0.25


def suppress_duplicates(
    detections: Sequence[HandDetection], max_distance: float = DUPLICATE_DISTANCE
) -> tuple[list[HandDetection], int]:
    """Drop detections that duplicate a higher-scored one in the same image: mean
    keypoint distance below ``max_distance`` hand sizes. Returns (kept, number dropped);
    kept detections keep their input order."""
    order = sorted(range(len(detections)), key=lambda i: -detections[i].side_score)
    kept: list[int] = []
    for i in order:
        if all(keypoint_distance(detections[i], detections[k]) >= max_distance for k in kept):
            kept.append(i)
    kept.sort()
    return [detections[i] for i in kept], len(detections) - len(kept)


def _step_cost(a: HandDetection, b: HandDetection, dt: float, max_jump: float, max_speed: float) -> float:
    """Centroid step from ``a`` to ``b`` (``dt`` seconds later) over the largest plausible
    one, ``max_jump + max_speed * dt`` hand sizes: <= 1 is a plausible motion of one hand."""
    dist = np.linalg.norm(b.centroid_px - a.centroid_px) / max(a.scale_px, b.scale_px, MIN_HAND_SCALE_PX)
    return float(dist / (max_jump + max_speed * dt))


def _link_frames(frames, times, max_hands: int, max_jump: float, max_speed: float, max_gap_s: float):
    """Frame-to-frame pass: Hungarian assignment of each frame's detections to the tracklets
    seen within ``max_gap_s``, gated by ``_step_cost <= 1``, on the step cost (from the
    last detection, or from where the tracklet's last velocity carries it, whichever is
    nearer) plus ``SIDE_COST`` times the gap between the detection's and the tracklet's
    recent mean P(right)."""
    tracklets: list[tuple[list[int], list[HandDetection]]] = []
    live: list[int] = []
    for f, dets in enumerate(frames):
        dets = sorted(dets, key=lambda d: -d.side_score)[:max_hands]
        live = [k for k in live if times[f] - times[tracklets[k][0][-1]] <= max_gap_s + 1e-9]
        cost = np.full((len(live), len(dets)), np.inf)
        for r, k in enumerate(live):
            idx, seq = tracklets[k]
            dt = times[f] - times[idx[-1]]
            p_right = np.mean([d.right_prob for d in seq[-SIDE_MEMORY:]])
            for c, det in enumerate(dets):
                step = _step_cost(seq[-1], det, dt, max_jump, max_speed)
                if len(seq) > 1:  # constant-velocity prediction, for fast hands
                    rate = dt / max(times[idx[-1]] - times[idx[-2]], 1e-9)
                    shift = (seq[-1].centroid_px - seq[-2].centroid_px) * rate
                    predicted = dataclasses.replace(seq[-1], keypoints2d_px=seq[-1].keypoints2d_px + shift)
                    step = min(step, _step_cost(predicted, det, dt, max_jump, max_speed))
                if step <= 1.0:
                    cost[r, c] = step + SIDE_COST * abs(det.right_prob - p_right)
        matched: set[int] = set()
        if cost.size and np.isfinite(cost).any():
            rows, cols = linear_sum_assignment(np.where(np.isfinite(cost), cost, 1e9))
            for r, c in zip(rows, cols):
                if np.isfinite(cost[r, c]):
                    tracklets[live[r]][0].append(f)
                    tracklets[live[r]][1].append(dets[c])
                    matched.add(c)
        for c, det in enumerate(dets):
            if c not in matched:
                tracklets.append(([f], [det]))
                live.append(len(tracklets) - 1)
    return tracklets


def _side_votes(dets: Sequence[HandDetection]) -> tuple[np.ndarray, np.ndarray]:
    """Per detection, (n,) each in [-1, 1], positive = right: the detector's label vote
    ``2 P(right) - 1`` and the chirality vote ``tanh(chirality / CHIRALITY_SCALE)`` of its
    3D landmarks (NaN without them)."""
    label = np.array([2.0 * d.right_prob - 1.0 for d in dets])
    geometry = np.full(len(dets), np.nan)
    has = [k for k, d in enumerate(dets) if d.landmarks3d_m is not None]
    if has:
        geometry[has] = np.tanh(chirality_score(np.stack([dets[k].landmarks3d_m for k in has])) / CHIRALITY_SCALE)
    return label, geometry


def _side_evidence(seq: Sequence[HandDetection]) -> tuple[float, float]:
    """Summed side votes of a detection list: the labels alone, and labels plus chirality
    (as ``decide_side`` weighs them); > 0 right, < 0 left."""
    label, geometry = _side_votes(seq)
    return float(label.sum()), float(label.sum() + np.nansum(geometry))


def _sides_contradict(ea: tuple[float, float], eb: tuple[float, float]) -> bool:
    """Two tracklets' ``_side_evidence`` name opposite sides with at least
    ``SIDE_EVIDENCE`` each, by the labels and by labels plus chirality alike: either
    kind alone can be wrong (labels swap on a hand seen edge-on or from the back; the
    chirality of small hands' 3D landmarks is noisy)."""
    return all(x * y < 0 and min(abs(x), abs(y)) >= SIDE_EVIDENCE for x, y in zip(ea, eb))


def _stitch_cost(a, b, ea: tuple[float, float], eb: tuple[float, float], times, others: np.ndarray,
                 max_hands: int, max_jump: float, max_speed: float, max_gap_s: float) -> float:
    """Cost of tracklet ``b`` continuing tracklet ``a`` (inf where it cannot): ``b`` starts
    after ``a`` ends, at most ``max_gap_s`` later, at a plausible step, their sides
    (``ea``, ``eb``: ``_side_evidence``) do not contradict each other
    (``_sides_contradict``), and no frame of the gap already shows ``max_hands`` hands in
    ``others`` (per frame, the detections of the other tracklets). The cost is the step
    cost plus ``STITCH_SIDE_COST`` times the gap between their mean P(right)."""
    last, first = a[0][-1], b[0][0]
    dt = times[first] - times[last]
    if first <= last or dt > max_gap_s + 1e-9 or (others[last + 1 : first] >= max_hands).any():
        return np.inf
    if _sides_contradict(ea, eb):
        return np.inf
    step = _step_cost(a[1][-1], b[1][0], dt, max_jump, max_speed)
    if step > 1.0:
        return np.inf
    side_gap = abs(np.mean([d.right_prob for d in a[1]]) - np.mean([d.right_prob for d in b[1]]))
    return step + STITCH_SIDE_COST * float(side_gap)


def _stitch(tracklets, times, n_frames: int, max_hands: int, max_jump: float, max_speed: float, max_gap_s: float):
    """One assignment of tracklet ends to later tracklet starts (Hungarian, scipy) that
    makes as many links as it can at the least total ``_stitch_cost``; chains of linked
    tracklets become tracks."""
    n = len(tracklets)
    count = np.zeros(n_frames, dtype=int)
    for idx, _ in tracklets:
        count[idx] += 1
    cost = np.full((n, n), np.inf)
    evidence = [_side_evidence(t[1]) for t in tracklets]
    for i, a in enumerate(tracklets):
        for j, b in enumerate(tracklets):
            if i != j:
                others = count.copy()
                others[a[0]] -= 1
                others[b[0]] -= 1
                cost[i, j] = _stitch_cost(a, b, evidence[i], evidence[j], times, others, max_hands, max_jump,
                                          max_speed, max_gap_s)
    # a feasible link costs at most 1 + STITCH_SIDE_COST: each link taken lowers the total
    reward = 2.0 + STITCH_SIDE_COST
    successor: dict[int, int] = {}
    if n:
        rows, cols = linear_sum_assignment(np.where(np.isfinite(cost), cost - reward, 0.0))
        successor = {int(r): int(c) for r, c in zip(rows, cols) if np.isfinite(cost[r, c])}
    tracks = []
    for k in sorted(set(range(n)) - set(successor.values())):
        idx, dets = list(tracklets[k][0]), list(tracklets[k][1])
        while k in successor:
            k = successor[k]
            idx += tracklets[k][0]
            dets += tracklets[k][1]
        tracks.append((idx, dets))
    return tracks


def reject_outliers(
    frame_indices: Sequence[int], detections: Sequence[HandDetection], times: np.ndarray,
    jump: float = OUTLIER_JUMP, max_frames: int = OUTLIER_MAX_FRAMES,
) -> list[int]:
    """Positions (into ``detections``) of outlier runs: at most ``max_frames`` consecutive
    detections of a track that all sit more than ``jump`` hand sizes (centroid) away from
    the straight line, in time, between the detections just before and just after the
    run, and as far from both of those detections themselves: an excursion away and back.
    A run that stays near one of its neighbours is the hand moving fast across a gap
    (the line between sparse neighbours can pass far from it), not an outlier. Shorter
    runs are found first; each detection is rejected at most once."""
    n = len(detections)
    centroids = np.array([d.centroid_px for d in detections]).reshape(n, 2)
    scales = np.array([max(d.scale_px, MIN_HAND_SCALE_PX) for d in detections])
    t = np.asarray(times, dtype=np.float64)[list(frame_indices)]
    rejected: set[int] = set()
    for length in range(1, max_frames + 1):
        for i in range(1, n - length):
            run = range(i, i + length)
            pre, post = i - 1, i + length
            if rejected & {pre, post, *run}:
                continue
            w = (t[list(run)] - t[pre]) / (t[post] - t[pre])
            line = centroids[pre] + w[:, None] * (centroids[post] - centroids[pre])
            size = max(scales[pre], scales[post])
            off = np.stack([np.linalg.norm(centroids[list(run)] - c, axis=-1) for c in (line, centroids[pre], centroids[post])])
            if (off > jump * size).all():
                rejected.update(run)
    return sorted(rejected)


def link_tracks(
    frames: Sequence[Sequence[HandDetection]],
    timestamps: Sequence[float] | np.ndarray,
    max_hands: int = 2,
    max_gap_s: float = MAX_GAP_S,
    max_jump: float = 1.0,
    min_track_frames: int = 3,
    max_speed: float = MAX_HAND_SPEED,
) -> list[Track]:
    """Link per-frame detections into tracks, one per physical hand.

    Three passes: frame-to-frame linking into tracklets (``_link_frames``: gaps of ``dt``
    up to ``LINK_GAP_S``, steps up to ``max_jump * (1 + dt / LINK_GAP_S)``); stitching
    tracklets end to start as one hand could have made them (``_stitch``: sides that
    agree, gaps up to ``max_gap_s`` crossed at a plausible speed, never a bridged gap
    where ``max_hands`` other hands are already seen); then
    ``reject_outliers`` drops short runs of detections that jump away from the track and
    back (their frames become gaps, listed in ``Track.rejected_frames``).

    Args:
        frames: per frame, the detections in it (duplicates already suppressed).
        timestamps: (T,) seconds, increasing.
        max_hands: at most this many detections per frame are used (highest score first),
            and at most this many hands are ever shown in one frame.
        max_gap_s: longest detection gap a track bridges, seconds.
        max_jump: plausible centroid step between consecutive frames, hand sizes; a gap of
            ``dt`` seconds allows ``max_jump + max_speed * dt``.
        min_track_frames: tracks with fewer detections are dropped (spurious).
        max_speed: fastest plausible hand motion, hand sizes per second.

    Returns:
        Tracks numbered 0, 1, ... in order of their first frame.
    """
    times = np.asarray(timestamps, dtype=np.float64)
    if times.shape != (len(frames),):
        raise ValueError(f"timestamps: expected shape ({len(frames)},), got {times.shape}")
    if max_hands < 1 or max_gap_s < 0 or max_jump <= 0 or min_track_frames < 1 or max_speed < 0:
        raise ValueError("link_tracks: need max_hands >= 1, max_gap_s >= 0, max_jump > 0, min_track_frames >= 1, "
                         "max_speed >= 0")
    link_gap = min(LINK_GAP_S, max_gap_s)
    tracklets = _link_frames(frames, times, max_hands, max_jump, max_jump / max(link_gap, 1e-9), link_gap)
    tracks = _stitch(tracklets, times, len(frames), max_hands, max_jump, max_speed, max_gap_s)
    cleaned = []
    for idx, dets in tracks:
        bad = set(reject_outliers(idx, dets, times))
        keep = [k for k in range(len(idx)) if k not in bad]
        if len(keep) >= min_track_frames:
            cleaned.append(([idx[k] for k in keep], [dets[k] for k in keep], tuple(idx[k] for k in sorted(bad))))
    cleaned.sort(key=lambda t: t[0][0])
    return [Track(i, tuple(idx), tuple(dets), rejected) for i, (idx, dets, rejected) in enumerate(cleaned)]


def chirality_score(landmarks3d: np.ndarray) -> np.ndarray:
    """(..., 21, 3) 3D keypoints (right-handed frame, any units) -> (...) signed score,
    positive for a right hand, negative for a left one, ~0 for a flat hand (see the
    module docstring); dimensionless (distances over the wrist-middle1 length)."""
    p = np.asarray(landmarks3d, dtype=np.float64)
    if p.shape[-2:] != (21, 3):
        raise ValueError(f"landmarks3d: expected shape (..., 21, 3), got {p.shape}")
    wrist = p[..., _J["wrist"], :]
    normal = np.cross(p[..., _J["index1"], :] - wrist, p[..., _J["pinky1"], :] - wrist)
    normal = normal / np.maximum(np.linalg.norm(normal, axis=-1, keepdims=True), 1e-12)
    palm = p[..., [_J["wrist"], _J["index1"], _J["middle1"], _J["ring1"], _J["pinky1"]], :].mean(axis=-2)
    height = ((p[..., _DISTAL, :] - palm[..., None, :]) * normal[..., None, :]).sum(-1).mean(-1)
    length = np.maximum(np.linalg.norm(p[..., _J["middle1"], :] - wrist, axis=-1), 1e-12)
    return height / length


def decide_side(track: Track, label_weight: float = 1.0, geometry_weight: float = 1.0) -> SideDecision:
    """Handedness of a track: sign of ``label_weight * label_vote + geometry_weight *
    geometry_vote``. ``label_vote`` is the mean of (2 P(right) - 1) over frames;
    ``geometry_vote`` the mean of tanh(chirality / CHIRALITY_SCALE) over frames with 3D
    landmarks (None without any). Ties go to the label vote, then to 'right'."""
    label, geometry = _side_votes(track.detections)
    label_vote = float(label.mean())
    geometry_vote = float(np.nanmean(geometry)) if np.isfinite(geometry).any() else None
    total = label_weight * label_vote + (geometry_weight * geometry_vote if geometry_vote is not None else 0.0)
    if total == 0.0:
        total = label_vote
    side = "left" if total < 0 else "right"
    flips = int(sum(d.side != side for d in track.detections))
    return SideDecision(side, label_vote, geometry_vote, float(total), flips)
