"""Video protocol: occluder painting and the detection cache, the scores on hand-made
cases, and the quick variant on one shared clip (detections cached in pytest's cache
folder, so reruns skip MediaPipe)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import require
from handmotion.evaluate.video_clips import OCCLUDER_RGB, _pack, _unpack, occluder_over, paint
from handmotion.evaluate.video_scores import ASSIGN_RADIUS, FitHand, RefHand, flexion, interpolate_detections, score_clip
from handmotion.observe.detection import HandDetection

N = 30


def hand_px(center, size: float = 100.0, seed: int = 0) -> np.ndarray:
    return np.asarray(center, dtype=float) + np.random.default_rng(seed).uniform(-0.35, 0.35, (21, 2)) * size


def ref_hand(centers, present=None, seed: int = 0) -> RefHand:
    kp = np.stack([hand_px(c, seed=seed) for c in centers])
    present = np.ones(len(centers), dtype=bool) if present is None else present
    return RefHand(kp, present, np.full(len(centers), 0.95), np.full((len(centers), 21, 3), np.nan))


def fit_hand(kp: np.ndarray, drawn=None) -> FitHand:
    drawn = np.ones(len(kp), dtype=bool) if drawn is None else drawn
    return FitHand(kp, np.zeros((len(kp), 21, 3)), drawn, drawn.copy(), kp.copy())


def test_occluder_covers_the_box_and_paints_it() -> None:
    boxes = np.array([[100.0, 100.0, 200.0, 180.0]] * 5)
    present = np.array([True, False, True, True, True])
    occ = occluder_over(boxes, present, first_frame=1, n_frames=3)
    assert (occ.first_frame, occ.last_frame) == (1, 3) and occ.box_at(0) is None
    assert occ.box_at(1) == (75.0, 80.0, 225.0, 200.0)  # 25 % margin on every side; frame 1 borrows a neighbour's box
    image = paint(np.zeros((240, 320, 3), np.uint8), occ.box_at(2))
    assert (image[80:200, 75:225] == OCCLUDER_RGB).all() and image[79, 75:225].sum() == 0 and image[:, 226:].sum() == 0


def test_detection_cache_round_trip() -> None:
    a = HandDetection(hand_px((50, 60)), "right", 0.9, np.ones((21, 3)), np.full(21, 0.9))
    b = HandDetection(hand_px((150, 60), seed=1), "left", 0.7)
    frames, times = _unpack(_pack([[a, b], [], [b]], [0.0, 0.1, 0.2]))
    assert [len(f) for f in frames] == [2, 0, 1] and times.tolist() == [0.0, 0.1, 0.2]
    assert np.array_equal(frames[0][0].keypoints2d_px, a.keypoints2d_px) and frames[0][1].landmarks3d_m is None
    assert (frames[2][0].side, frames[2][0].side_score) == ("left", 0.7) and frames[2][0].keypoint_confidence is None
    assert np.array_equal(frames[0][0].keypoint_confidence, np.full(21, 0.9))


def test_flexion_and_interpolation() -> None:
    straight = np.zeros((21, 3))
    for chain in range(5):
        straight[1 + 4 * chain : 5 + 4 * chain, 0] = np.arange(1, 5)  # every finger along +x
    assert np.allclose(flexion(straight), 0.0)
    bent = straight.copy()
    bent[8, :] = [3.0, 1.0, 0.0]  # index tip bent 90 degrees at the DIP
    assert np.allclose(flexion(bent), [0, np.pi / 2, 0, 0, 0])
    kp = np.zeros((4, 21, 2))
    kp[0], kp[3] = 0.0, 3.0
    out = interpolate_detections(np.array([True, False, False, True]), kp)
    assert np.allclose(out[:, 0, 0], [0, 1, 2, 3])


def test_scores_on_hand_made_cases() -> None:
    """Two hands; the first covered on frames 10-19. Fitted hand A follows hand 0 exactly but
    is offset by 10 px (0.1 hand sizes of ~99 px) in the cover; fitted hand B sits on hand 1
    and a duplicate C sits on hand 1 too on frames 0-4, then drifts 3 hand sizes away."""
    centers0 = [(100 + 5 * f, 200) for f in range(N)]
    centers1 = [(400, 200)] * N
    refs = [ref_hand(centers0), ref_hand(centers1, seed=1)]
    size = refs[0].size_px
    kp_a = refs[0].keypoints2d_px.copy()
    kp_a[10:20] += [10.0, 0.0]
    kp_c = refs[1].keypoints2d_px.copy()
    kp_c[5:] += [3 * refs[1].size_px, 0.0]
    fa = fit_hand(kp_a)
    fa.detected[10:20] = False  # the detector lost hand 0 under the occluder
    fits = [fa, fit_hand(refs[1].keypoints2d_px.copy()), fit_hand(kp_c)]
    boxes = {f: (centers0[f][0] - 60.0, 100.0, centers0[f][0] + 60.0, 300.0) for f in range(10, 20)}
    s = score_clip(refs, fits, boxes)
    assert s["identity"] == [0, 1, 1] and s["tracks_per_hand"] == [1, 2]
    assert len(s["covered_fit"]) == 10 and np.allclose(s["covered_fit"], 10.0 / size)
    assert len(s["covered_interp"]) == 10 and max(s["covered_interp"]) < 1e-9  # straight-line motion: exact
    # A's own detections end at frame 9 and resume at 20 exactly on hand 0: interpolated, exact too
    assert len(s["covered_own_interp"]) == 10 and max(s["covered_own_interp"]) < 1e-9
    assert s["double_frames"] == 5  # frames 0-4: B and C on hand 1
    # C is drawn 3 hand sizes from hand 1 on frames 5-29, outside the cover window 10-19: 15 frames
    assert s["phantom_frames"] == 15
    # open frames: A's 20 and B's 30 exact; C's 30, of which 25 are 3 hand sizes off
    assert len(s["open"]) == 80 and np.isclose(s["open"], 3.0).sum() == 25 and np.isclose(s["open"], 0.0).sum() == 55
    jump = {j["hand"]: j for j in s["jumps"] if j["fit"] < 1.0}
    assert jump[0]["reference"] == pytest.approx(5.0 / size) and jump[0]["fit"] == pytest.approx(15.0 / size)


def test_jumps_inside_a_reference_gap_are_allowed_a_minimum_jerk_peak() -> None:
    """The reference moves 5 px per frame, then covers 60 px over a 6-frame detection gap
    (10 px per frame on average). A fit that crosses the gap rest-to-rest with a 16 px
    step exceeds the reference's largest move (the first score) but not 1.875 x 10 px (the
    second); one with a 22 px step exceeds both; outside the gap 6 px is too fast."""
    centers = [(100.0 + 5 * f, 200.0) for f in range(10)]
    centers += [(centers[-1][0] + 10 * k, 200.0) for k in range(1, 7)]
    centers += [(centers[-1][0] + 5 * k, 200.0) for k in range(1, 10)]
    present = np.ones(len(centers), dtype=bool)
    present[10:15] = False  # frames 9 -> 15 span 60 px
    ref = ref_hand(centers, present)
    size = ref.size_px

    def fit_with(steps_in_gap, late_step=5.0):
        x = [100.0 + 5 * f for f in range(10)]
        for d in steps_in_gap:
            x.append(x[-1] + d)
        while len(x) < len(centers):
            x.append(x[-1] + late_step)
        kp = ref.keypoints2d_px.copy()
        kp[:, 0] = np.stack([np.array(x), np.full(len(x), 200.0)], -1)  # the wrist
        return fit_hand(kp)

    def jump(fh):
        (j,) = score_clip([ref], [fh], {})["jumps"]
        return j

    smooth = jump(fit_with([4, 8, 12, 16, 12, 8]))  # 60 px, peak 16
    assert smooth["fit"] == pytest.approx(16 / size) and smooth["reference"] == pytest.approx(10 / size)
    assert smooth["excess_over_allowed"] == pytest.approx(0.0, abs=1e-9)  # its 5 px steps are the reference's
    fast = jump(fit_with([2, 4, 22, 22, 6, 4]))
    assert fast["excess_over_allowed"] == pytest.approx((22 - 18.75) / size)
    late = jump(fit_with([4, 8, 12, 16, 12, 8], late_step=6.0))
    assert late["excess_over_allowed"] == pytest.approx(1 / size)


def test_quick_video_protocol_on_a_shared_clip(shared_data, request) -> None:
    """One clip (``QUICK``: 'hungry', two hands, 49 frames), fast preset: every score is
    finite; the front-end targets hold (one track per hand, no double or phantom frames)
    and the fit's scores stay where they were measured (docs/benchmarks.md): open-frame
    alignment within 0.06 hand sizes, the covered hand followed (within half of
    ``ASSIGN_RADIUS``), finger flexion following the detector."""
    require("mediapipe")
    from handmotion.constants import TTA_VIEWS
    from handmotion.evaluate.video_protocol import QUICK, run_video_protocol

    cache = request.config.cache.mkdir("video_protocol_detections")
    report = run_video_protocol(QUICK, data_root=shared_data, cache_dir=cache)
    (clip,) = report["clips"]
    assert "skipped" not in clip, clip.get("skipped")
    assert report["fit_config"]["preset"] == "fast"  # the report records the config that ran
    assert report["settings"]["tta_views"] == TTA_VIEWS  # the fitted clip's confidence as `handmotion fit` gives it
    summary = next(iter(report["summaries"].values()))
    for key in ("covered_fit", "covered_interp", "open", "max_jump_excess", "flexion_correlation_mean"):
        assert summary[key] is not None and math.isfinite(summary[key]), key
    assert clip["hands"] == 2 and clip["tracks_per_hand"] == [1, 1] and clip["tracks_without_hand"] == 0
    assert summary["double_frames"] == 0 and summary["phantom_frames"] == 0
    assert summary["covered_own_interp"] is not None and math.isfinite(summary["covered_own_interp"])
    assert summary["covered_frames"] >= 15 and summary["covered_missing_frames"] == 0
    assert summary["open"] < 0.06
    # The fitted hand stays on the covered hand. Against interpolation: 1.29x, then 1.52x after
    # earlier fit changes, 1.78x with stop 12's translation terms, 2.8x (0.18 against 0.06 hand
    # sizes) with the gap solve's acceleration weight of 14904e7, which carries a hand's speed
    # into a cover and costs the covers of hands that barely move, as hungry's (the default
    # preset's held-out table gives 0.18 / 0.06 too, docs/benchmarks.md). A lost hand sits
    # further than ASSIGN_RADIUS from its hand.
    assert summary["covered_fit"] < 0.5 * ASSIGN_RADIUS
    assert summary["flexion_correlation_mean"] > 0.6


def test_a_bridged_hand_beside_its_unseen_hand_is_not_a_double() -> None:
    """Hands pressed together: the clean clip loses hand 1 on frames 5-24, where hand 1's
    fitted track bridges its gap right beside hand 0. The track still belongs to hand 1
    (its detections follow it) and those frames are not double (hand 1 may be there,
    unseen); the frames where the clean clip shows hand 1 elsewhere are."""
    centers0 = [(200, 200)] * N
    centers1 = [(230, 200)] * 5 + [(600, 200)] * 20 + [(230, 200)] * 5
    seen1 = np.ones(N, dtype=bool)
    seen1[5:25] = False
    refs = [ref_hand(centers0), ref_hand(centers1, seen1, seed=1)]
    kp_b = refs[1].keypoints2d_px.copy()
    kp_b[5:25] = refs[0].keypoints2d_px[5:25]  # bridged onto hand 0
    fb = fit_hand(kp_b)
    fb.detected[5:25] = False
    s = score_clip(refs, [fit_hand(refs[0].keypoints2d_px.copy()), fb], {})
    assert s["identity"] == [0, 1] and s["tracks_per_hand"] == [1, 1]
    assert s["double_frames"] == 0 and s["phantom_frames"] == 0
    seen = score_clip([refs[0], ref_hand(centers1, seed=1)], [fit_hand(refs[0].keypoints2d_px.copy()), fb], {})
    assert seen["identity"] == [0, 1] and seen["double_frames"] == 20 and seen["phantom_frames"] == 20
