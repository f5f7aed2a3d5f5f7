"""Scores of the video protocol: fitted hands against the clean clip's detections.

Pure numpy on per-frame arrays of one clip. The reference is the detector on the
clean clip, tracked: ``RefHand`` per physical hand (the clean clip's tracks). A fitted
hand (``FitHand``) is one fitted track of the occluded clip, its joints projected into
the image.

Units. Distances are in *hand sizes*: per physical hand, the median over the clean
clip of the diagonal of its 21 reference keypoints' bounding box (pixels). A keypoint
error is the mean over the 21 keypoints of the pixel distance, over the hand size.

Definitions (constants below):

- A fitted hand's *identity* is the physical hand it sits on (mean keypoint error
  under ``ASSIGN_RADIUS``) on most of the open frames where its track has a detection
  (the hand its detections follow; bridged frames vote only for a track with no
  detection on an open frame); None if it sits on none.
- A reference keypoint is *hidden* when it lies inside the painted occluder; a hand's
  frame is *covered* when at least half its keypoints are hidden, *open* when none is.
- *covered error*: on the covered frames of each hand, the fitted hand of that identity
  against the reference (frames with no fitted hand of that identity count as missing);
  beside it, linear interpolation in time of the occluded clip's detections of that hand
  on frames that are not covered (held constant before the first / after the last).
  That baseline knows what a user does not: where the occluder is and which detections
  belong to the hand (the reference picks them). So also *covered error of the tracks'
  own evidence*: on the same frames, the same fitted tracks' detections, linearly
  interpolated over the frames each track has none (the raw detector plus interpolation,
  what a user has without the fit).
- *open error* (alignment): on open frames whose reference detection has a handedness
  score of at least ``CONFIDENT_SCORE`` (the detector's confidence without TTA), the
  fitted hand against the reference; also per keypoint, and against the fit's own
  evidence (the occluded clip's detection it was fitted to) on those frames: an offset
  there is in the fit, not in the evidence.
- *tracks per hand*: fitted tracks of each identity; tracks with no identity count
  separately.
- *double frames*: frames where two fitted hands sit (within ``ASSIGN_RADIUS``) on one hand.
  A fitted hand sitting on another hand than its identity, on a frame where the clean
  clip has no detection of its own hand, is not counted there: it may be on its own
  hidden hand (hands pressed together), as for phantom frames.
- *phantom frames*: outside the occluder's window, frames where a fitted hand is drawn
  with no identity, or more than ``PHANTOM_RADIUS`` from its identity's reference
  detection in that frame (a bridged gap drawn where the hand is not). Frames of a
  bridged gap where the clean clip has no detection of that hand are not counted.
- *jump*: the largest frame-to-frame move of the fitted wrist (hand sizes) against the
  largest per-frame move of the reference wrist; a move across a detection gap of the
  reference counts as its per-frame average (the distance over the frames it spans).
  A per-frame average is no bound on the fastest frame of a smooth move that starts and
  ends slower, so a second score allows each step of the fit the reference's largest
  move between consecutive detections and, inside a detection gap of the reference, at
  least ``MIN_JERK_PEAK`` times the gap's average (*excess over what the reference
  allows*).
- *flexion*: per finger, the sum of the angles between consecutive 3D bones (wrist to
  MCP, MCP to PIP, PIP to DIP, DIP to tip; thumb from its CMC), for the fitted joints and
  the detector's 3D landmarks, on confident open frames; the Pearson correlation per
  finger over all such frames.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from handmotion.hand.joints import FINGERS, OPENPOSE_JOINT_NAMES

#: A fitted hand sits on a physical hand when its mean keypoint error is below this (hand sizes).
ASSIGN_RADIUS = 0.5
#: A fitted hand further than this from its own hand's reference detection is drawn where the hand is not.
PHANTOM_RADIUS = 1.0
#: Open-frame alignment uses reference detections whose handedness score reaches this.
CONFIDENT_SCORE = 0.8
#: A hand's frame is covered when at least this fraction of its reference keypoints is hidden.
COVERED_FRACTION = 0.5
#: Peak over average speed of a minimum-jerk move from rest to rest (Flash & Hogan 1985,
#: "The coordination of arm movements"): what a gap of the reference allows a fitted step.
MIN_JERK_PEAK = 1.875

_J = {name: i for i, name in enumerate(OPENPOSE_JOINT_NAMES)}
WRIST = _J["wrist"]
#: Per finger, the keypoint chain from the wrist to the tip.
FINGER_CHAINS: dict[str, list[int]] = {
    finger: [WRIST] + [_J[f"{finger}{k}"] for k in ("1", "2", "3", "_tip")] for finger in FINGERS
}


@dataclasses.dataclass(frozen=True)
class RefHand:
    """One physical hand in the clean clip, per video frame: ``keypoints2d_px (T,21,2)``,
    ``present (T,)``, ``score (T,)`` handedness score, ``landmarks3d (T,21,3)`` (NaN where absent)."""

    keypoints2d_px: np.ndarray
    present: np.ndarray
    score: np.ndarray
    landmarks3d: np.ndarray

    @property
    def size_px(self) -> float:
        kp = self.keypoints2d_px[self.present]
        return float(np.median(np.linalg.norm(kp.max(axis=1) - kp.min(axis=1), axis=-1)))


@dataclasses.dataclass(frozen=True)
class FitHand:
    """One fitted track, per video frame: ``keypoints2d_px (T,21,2)`` (projected joints),
    ``joints3d (T,21,3)``, ``drawn (T,)`` (inside the track's span), ``detected (T,)``
    (the occluded clip's detection of this track exists), ``detections_px (T,21,2)``."""

    keypoints2d_px: np.ndarray
    joints3d: np.ndarray
    drawn: np.ndarray
    detected: np.ndarray
    detections_px: np.ndarray


def keypoint_error(a_px: np.ndarray, b_px: np.ndarray, size_px: float) -> np.ndarray:
    """(..., 21, 2) x2 -> (...) mean keypoint distance in hand sizes."""
    return np.linalg.norm(a_px - b_px, axis=-1).mean(-1) / size_px


def hidden_fraction(ref: RefHand, boxes: dict[int, tuple[float, float, float, float]]) -> np.ndarray:
    """(T,) fraction of the hand's reference keypoints inside the occluder box of each frame."""
    out = np.zeros(len(ref.present))
    for f, (x0, y0, x1, y1) in boxes.items():
        if ref.present[f]:
            kp = ref.keypoints2d_px[f]
            out[f] = np.mean((kp[:, 0] >= x0) & (kp[:, 0] <= x1) & (kp[:, 1] >= y0) & (kp[:, 1] <= y1))
    return out


def flexion(points: np.ndarray) -> np.ndarray:
    """(..., 21, 3) -> (..., 5) per-finger flexion, radians (sum of angles between consecutive bones)."""
    out = []
    for chain in FINGER_CHAINS.values():
        bones = np.diff(points[..., chain, :], axis=-2)
        bones = bones / np.maximum(np.linalg.norm(bones, axis=-1, keepdims=True), 1e-12)
        cos = np.clip((bones[..., 1:, :] * bones[..., :-1, :]).sum(-1), -1.0, 1.0)
        out.append(np.arccos(cos).sum(-1))
    return np.stack(out, axis=-1)


def interpolate_detections(detected: np.ndarray, keypoints_px: np.ndarray) -> np.ndarray:
    """(T,) bool, (T, 21, 2) -> (T, 21, 2): linear interpolation in frame index of the
    keypoints over frames without a detection, held constant at the ends."""
    frames = np.flatnonzero(detected)
    t = np.arange(len(detected))
    flat = keypoints_px[frames].reshape(len(frames), -1)
    return np.stack([np.interp(t, frames, flat[:, k]) for k in range(flat.shape[1])], axis=-1).reshape(-1, 21, 2)


def score_clip(refs: list[RefHand], fits: list[FitHand], boxes: dict[int, tuple[float, float, float, float]]) -> dict:
    """All protocol scores of one clip (see the module docstring); per-frame error lists
    are returned for pooling across clips."""
    n = len(refs[0].present) if refs else 0
    sizes = [r.size_px for r in refs]
    hidden = [hidden_fraction(r, boxes) for r in refs]
    covered = [(h >= COVERED_FRACTION) & r.present for h, r in zip(hidden, refs)]
    open_ = [(h == 0) & r.present for h, r in zip(hidden, refs)]
    # per fitted hand and frame: the physical hand it sits on (-1: none)
    on = np.full((len(fits), n), -1)
    for k, fh in enumerate(fits):
        for f in np.flatnonzero(fh.drawn):
            errs = [keypoint_error(fh.keypoints2d_px[f], r.keypoints2d_px[f], s) if r.present[f] else np.inf
                    for r, s in zip(refs, sizes)]
            if errs and min(errs) < ASSIGN_RADIUS:
                on[k, f] = int(np.argmin(errs))
    identity = []
    any_open = np.any(open_, axis=0) if open_ else np.zeros(n, dtype=bool)
    for k, fh in enumerate(fits):
        # which hand the track's own detections follow; bridged frames only where it has none open
        votes = [v for v in on[k, fh.detected & any_open] if v >= 0] or [v for v in on[k, fh.drawn & any_open] if v >= 0]
        identity.append(int(np.bincount(votes).argmax()) if votes else None)

    covered_fit, covered_interp, covered_own, covered_missing = [], [], [], 0
    own_interp = [interpolate_detections(fh.detected, fh.detections_px) if fh.detected.any() else None for fh in fits]
    open_err, open_kp, open_evidence, flex_fit, flex_ref = [], [], [], [], []
    for p, (ref, size) in enumerate(zip(refs, sizes)):
        mine = [k for k in range(len(fits)) if identity[k] == p]
        # occluded-clip detections of this hand on frames it is not covered
        det_ok = np.zeros(n, dtype=bool)
        det_px = np.zeros((n, 21, 2))
        for k in range(len(fits)):
            hit = fits[k].detected & ~covered[p] & ref.present
            hit &= keypoint_error(fits[k].detections_px, ref.keypoints2d_px, size) < ASSIGN_RADIUS
            det_ok |= hit
            det_px[hit] = fits[k].detections_px[hit]
        interp = interpolate_detections(det_ok, det_px) if det_ok.any() else None
        for f in np.flatnonzero(covered[p]):
            drawn = [k for k in mine if fits[k].drawn[f]]
            if not drawn:
                covered_missing += 1
            else:
                covered_fit.append(min(keypoint_error(fits[k].keypoints2d_px[f], ref.keypoints2d_px[f], size)
                                       for k in drawn))
                covered_own.append(min(keypoint_error(own_interp[k][f], ref.keypoints2d_px[f], size)
                                       for k in drawn if own_interp[k] is not None))
            if interp is not None:
                covered_interp.append(float(keypoint_error(interp[f], ref.keypoints2d_px[f], size)))
        for k in mine:
            good = open_[p] & fits[k].drawn & (ref.score >= CONFIDENT_SCORE)
            per_kp = np.linalg.norm(fits[k].keypoints2d_px[good] - ref.keypoints2d_px[good], axis=-1) / size
            open_err += per_kp.mean(-1).tolist()
            open_kp.append(per_kp)
            own = good & fits[k].detected
            open_evidence += keypoint_error(fits[k].keypoints2d_px[own], fits[k].detections_px[own], size).tolist()
            has3d = good & np.isfinite(ref.landmarks3d).all(axis=(1, 2))
            flex_fit.append(flexion(fits[k].joints3d[has3d]))
            flex_ref.append(flexion(ref.landmarks3d[has3d]))

    tracks_per_hand = [sum(identity[k] == p for k in range(len(fits))) for p in range(len(refs))]
    # a fitted hand on another hand than its own, while the clean clip does not show its own, may
    # sit on its hidden hand (hands pressed together): not counted, as for phantom frames
    counted = on.copy()
    for k, p in enumerate(identity):
        if p is not None:
            counted[k, (on[k] != p) & ~refs[p].present] = -1
    double = int(sum(np.bincount(counted[:, f][counted[:, f] >= 0], minlength=1).max(initial=0) >= 2 for f in range(n)))
    phantom = 0
    for k, fh in enumerate(fits):
        for f in np.flatnonzero(fh.drawn):
            if f in boxes:
                continue
            p = identity[k]
            if p is None:
                phantom += 1
            elif refs[p].present[f]:
                err = keypoint_error(fh.keypoints2d_px[f], refs[p].keypoints2d_px[f], sizes[p])
                phantom += int(err > PHANTOM_RADIUS)
    jumps = []
    for k, fh in enumerate(fits):
        p = identity[k]
        if p is None:
            continue
        steps = np.flatnonzero(fh.drawn[1:] & fh.drawn[:-1])
        fit_moves = np.linalg.norm(np.diff(fh.keypoints2d_px[:, WRIST], axis=0), axis=-1)  # (n-1,) px
        fit_jump = fit_moves[steps].max(initial=0.0)
        seen = np.flatnonzero(refs[p].present)
        spans = np.diff(seen)
        moves = np.linalg.norm(np.diff(refs[p].keypoints2d_px[seen, WRIST], axis=0), axis=-1) / spans
        ref_jump = moves.max(initial=0.0)
        allowed = np.full(n - 1, moves[spans == 1].max(initial=0.0))  # px per step
        for i in np.flatnonzero(spans > 1):
            gap = slice(seen[i], seen[i + 1])
            allowed[gap] = np.maximum(allowed[gap], MIN_JERK_PEAK * moves[i])
        excess = (fit_moves[steps] - allowed[steps]).max(initial=-np.inf)
        jumps.append({"hand": p, "fit": float(fit_jump / sizes[p]), "reference": float(ref_jump / sizes[p]),
                      "excess_over_allowed": float(excess / sizes[p]) if steps.size else None})
    return {
        "hands": len(refs), "hand_size_px": [round(s, 1) for s in sizes], "fitted_tracks": len(fits),
        "identity": identity, "tracks_per_hand": tracks_per_hand,
        "tracks_without_hand": sum(i is None for i in identity),
        "double_frames": double, "phantom_frames": phantom, "covered_missing_frames": covered_missing,
        "covered_fit": covered_fit, "covered_interp": covered_interp, "covered_own_interp": covered_own,
        "open": open_err, "jumps": jumps,
        "open_vs_evidence": open_evidence,
        "open_per_keypoint": np.concatenate(open_kp).mean(0).tolist() if open_kp else None,
        "flexion_fit": np.concatenate(flex_fit).tolist() if flex_fit else [],
        "flexion_ref": np.concatenate(flex_ref).tolist() if flex_ref else [],
    }


def flexion_correlation(fit: np.ndarray, ref: np.ndarray) -> dict[str, float | None]:
    """(N, 5) x2 -> Pearson correlation per finger (None with fewer than 3 frames or no variation)."""
    out: dict[str, float | None] = {}
    for i, finger in enumerate(FINGERS):
        a, b = fit[:, i] if len(fit) else np.zeros(0), ref[:, i] if len(ref) else np.zeros(0)
        ok = len(a) >= 3 and a.std() > 0 and b.std() > 0
        out[finger] = float(np.corrcoef(a, b)[0, 1]) if ok else None
    return out
