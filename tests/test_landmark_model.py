"""Landmark-only fast path: crop geometry (analytic), the tracker's search policy and
crop TTA with fake networks, and the real network against MediaPipe's own video mode
on the shared video."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from conftest import require
from handmotion.observe import hand_tracker
from handmotion.observe.detection import HandDetection
from handmotion.observe.landmark_model import (INPUT_SIZE, ROI_SCALE, HandRoi, LandmarkResult, crop_affine,
                                               roi_from_keypoints)
from handmotion.observe.tta import DEFAULT_ROTATION_DEG, DEFAULT_SCALE, crop_tta_sigma, keypoint_sigma_px


def upright_hand(center=(300.0, 200.0), size=100.0) -> np.ndarray:
    """(21, 2) keypoints of a hand pointing up (fingers at smaller y): wrist below, the
    index/middle/ring PIPs straight above it on average, the rest jittered."""
    kp = np.array([(0.0, 0.5)] + [(-0.4 + 0.2 * finger, 0.2 - 0.2 * k) for finger in range(5) for k in range(4)])
    kp = kp + np.random.default_rng(3).uniform(-0.02, 0.02, kp.shape)
    kp[[0, 6, 10, 14]] = [(0.0, 0.5), (-0.2, 0.0), (0.0, 0.0), (0.2, 0.0)]
    return np.asarray(center) + size * kp


def rotate_about(points: np.ndarray, center: np.ndarray, angle: float) -> np.ndarray:
    """Turn points clockwise on screen (image y down) by ``angle`` radians about ``center``."""
    c, s = math.cos(angle), math.sin(angle)
    return center + (points - center) @ np.array([[c, -s], [s, c]]).T


def test_roi_of_an_upright_hand_and_its_equivariance() -> None:
    kp = upright_hand()
    roi = roi_from_keypoints(kp)
    assert roi.rotation_rad == pytest.approx(0.0, abs=1e-12)
    pts = kp[[0, 1, 2, 3, 5, 6, 9, 10, 13, 14, 17, 18]]
    width, height = pts.max(0) - pts.min(0)
    assert roi.size_px == pytest.approx(ROI_SCALE * max(width, height))
    box_center = (pts.max(0) + pts.min(0)) / 2
    np.testing.assert_allclose(roi.center_px, box_center + [0.0, -0.1 * height])  # shifted up by 0.1 box heights
    for angle in (0.3, -1.2, 2.5, math.pi):
        pivot = np.array([250.0, 260.0])
        turned = roi_from_keypoints(rotate_about(kp, pivot, angle))
        d = (turned.rotation_rad - angle + math.pi) % (2 * math.pi) - math.pi
        assert d == pytest.approx(0.0, abs=1e-9)
        assert turned.size_px == pytest.approx(roi.size_px)
        np.testing.assert_allclose(turned.center_px, rotate_about(np.array(roi.center_px), pivot, angle), atol=1e-9)


def test_crop_affine_maps_the_roi_onto_the_network_input() -> None:
    roi = HandRoi((400.0, 300.0), 200.0, math.pi / 2)  # crop's up axis = the image's right
    A = crop_affine(roi)
    np.testing.assert_allclose(A[:, :2] @ [400.0, 300.0] + A[:, 2], [INPUT_SIZE / 2] * 2)
    right_of_center = A[:, :2] @ [450.0, 300.0] + A[:, 2]  # 50 px towards the fingers
    np.testing.assert_allclose(right_of_center, [INPUT_SIZE / 2, INPUT_SIZE / 2 - 50 * INPUT_SIZE / 200.0])
    zoomed = crop_affine(roi.transformed(0.0, 2.0))
    np.testing.assert_allclose(np.linalg.det(zoomed[:, :2]), 4 * np.linalg.det(A[:, :2]))


class FakeLandmarks:
    """Landmark network stand-in: returns the ``truth`` hand nearest the crop, moved by
    +offset on even calls' crops, -offset on odd ones, with the given presence (with
    ``reach_px``: only where that hand's keypoint centre lies within ``reach_px`` of the
    crop's centre, 0.1 elsewhere); records the crops."""

    def __init__(self, truth: list[np.ndarray], offset: float = 0.0, presence: float = 0.9,
                 reach_px: float | None = None):
        self.truth, self.offset, self.presence, self.reach_px = truth, offset, presence, reach_px
        self.rois: list[HandRoi] = []
        self.calls = 0

    def __call__(self, image, rois):
        self.calls += 1
        out, presence = [], []
        for roi in rois:
            self.rois.append(roi)
            nearest = min(self.truth, key=lambda kp: np.linalg.norm(kp.mean(0) - roi.center_px))
            sign = 1.0 if len(self.rois) % 2 else -1.0
            out.append(nearest + sign * self.offset)
            near = self.reach_px is None or np.linalg.norm(nearest.mean(0) - roi.center_px) < self.reach_px
            presence.append(self.presence if near else 0.1)
        n = len(rois)
        return LandmarkResult(np.array(out).reshape(n, 21, 2), np.array(presence), np.full(n, 0.9),
                              np.zeros((n, 21, 3)))


class FakeSearch:
    """Palm-detector search stand-in: finds the hands in ``found`` (a list, shared)."""

    def __init__(self, found: list[np.ndarray], **_):
        self.found, self.calls, self.settings = found, 0, {}

    def __call__(self, image):
        self.calls += 1
        return [HandDetection(kp, "right", 0.9) for kp in self.found]

    def close(self):
        pass


def test_tracker_searches_only_when_needed(monkeypatch) -> None:
    a, b = upright_hand((200.0, 200.0)), upright_hand((600.0, 200.0))
    found = [a]
    monkeypatch.setattr(hand_tracker, "MediaPipeHandDetector", lambda **kw: FakeSearch(found))
    monkeypatch.setattr(hand_tracker, "LandmarkModel", lambda complexity: FakeLandmarks([a, b]))
    image = np.zeros((480, 800, 3), np.uint8)
    tracker = hand_tracker.HandTracker(max_num_hands=2, search_interval=4)
    searched = []
    for frame in range(12):
        if frame == 6:
            found.append(b)  # a second hand enters
        before = tracker.n_searches
        hands = tracker(image)
        searched.append(tracker.n_searches > before)
        assert len(hands) == (1 if frame < 8 else 2)
    # first frame, then every 4th frame while fewer than 2 hands are tracked; none once both are
    assert searched == [True, False, False, False, True, False, False, False, True, False, False, False]
    # a search that finds a tracked hand again does not duplicate it
    one = hand_tracker.HandTracker(max_num_hands=1, search_interval=1)
    found[:] = [a]
    for _ in range(3):
        assert len(one(image)) == 1
    assert one.n_searches == 1  # with max hands tracked, no search


def test_tracker_merges_tracked_hands_that_converge_and_counts_them(monkeypatch) -> None:
    a, b = upright_hand((200.0, 200.0)), upright_hand((600.0, 200.0))
    net = FakeLandmarks([a, b])
    monkeypatch.setattr(hand_tracker, "MediaPipeHandDetector", lambda **kw: FakeSearch([a, b]))
    monkeypatch.setattr(hand_tracker, "LandmarkModel", lambda complexity: net)
    tracker = hand_tracker.HandTracker(max_num_hands=2, search_interval=100)
    image = np.zeros((480, 800, 3), np.uint8)
    assert len(tracker(image)) == 2 and tracker.n_merged == 0
    net.truth = [a]  # both crops now land on hand a: one hand, counted once
    hands = tracker(image)
    assert len(hands) == 1 and tracker.n_merged == 1
    np.testing.assert_allclose(hands[0].keypoints2d_px, a)


def test_tracker_searches_at_once_when_a_hand_is_lost_and_keeps_only_confirmed_searches(monkeypatch) -> None:
    a = upright_hand()
    net, search = FakeLandmarks([a], reach_px=100.0), FakeSearch([a])
    monkeypatch.setattr(hand_tracker, "MediaPipeHandDetector", lambda **kw: search)
    monkeypatch.setattr(hand_tracker, "LandmarkModel", lambda complexity: net)
    tracker = hand_tracker.HandTracker(max_num_hands=1, min_tracking_confidence=0.5, search_interval=100)
    image = np.zeros((480, 800, 3), np.uint8)
    tracker(image)
    tracker(image)
    assert tracker.n_searches == 1
    net.presence = 0.2
    assert len(tracker(image)) == 0 and tracker.n_searches == 2  # lost by tracking; the search not confirmed
    assert tracker.n_unconfirmed == 1
    net.presence = 0.9
    moved = upright_hand((600.0, 300.0))
    net.truth[:] = [moved]
    search.found[:] = [moved]
    hands = tracker(image)  # nothing tracked: a search, confirmed on the hand's own crop
    assert len(hands) == 1 and tracker.n_searches == 3 and tracker.n_unconfirmed == 1
    np.testing.assert_allclose(hands[0].keypoints2d_px, moved)
    with pytest.raises(ValueError, match="search_interval"):
        hand_tracker.HandTracker(search_interval=0)


class SalientSearch:
    """Palm-detector stand-in that, like MediaPipe's on two touching hands, finds only the
    first hand of ``hands`` whose keypoint centre is not painted over (``MASK_RGB``), a
    little off where the landmark network puts it."""

    def __init__(self, hands: list[np.ndarray], **_):
        self.hands, self.calls, self.settings = hands, 0, {}

    def __call__(self, image):
        self.calls += 1
        for kp in self.hands:
            x, y = np.round(kp.mean(0)).astype(int)
            if tuple(image[y, x]) != hand_tracker.MASK_RGB:
                return [HandDetection(kp + 3.0, "left", 0.9)]
        return []

    def close(self):
        pass


def test_paint_out_fills_the_grown_keypoint_hull_and_nothing_else() -> None:
    kp = upright_hand((200.0, 200.0), 100.0)
    image = np.zeros((400, 400, 3), np.uint8)
    painted = hand_tracker.paint_out(image, [HandDetection(kp, "right", 0.9)], growth=0.1)
    assert image.max() == 0  # the input is left alone
    inside = painted.reshape(-1, 3).any(axis=1).reshape(400, 400)
    assert (painted[inside] == hand_tracker.MASK_RGB).all()
    ys, xs = np.nonzero(inside)
    lo, hi = kp.min(0), kp.max(0)
    centre = kp[[0, 1, 2, 3, 4, 8, 12, 16, 20]].mean(0)  # about the hull's mean vertex
    assert xs.min() < lo[0] and xs.max() > hi[0] and ys.min() < lo[1] and ys.max() > hi[1]  # grown past the keypoints
    assert xs.max() - xs.min() < 1.2 * (hi[0] - lo[0]) + 2 and ys.max() - ys.min() < 1.2 * (hi[1] - lo[1]) + 2
    assert inside[int(centre[1]), int(centre[0])] and not inside[20, 20]


def test_a_hand_touching_a_tracked_one_is_found_with_the_tracked_one_painted_out(monkeypatch) -> None:
    a, b = upright_hand((200.0, 200.0)), upright_hand((290.0, 220.0))  # b overlaps a's side
    search = SalientSearch([a, b])
    monkeypatch.setattr(hand_tracker, "MediaPipeHandDetector", lambda **kw: search)
    monkeypatch.setattr(hand_tracker, "LandmarkModel", lambda complexity: FakeLandmarks([a, b]))
    image = np.zeros((480, 800, 3), np.uint8)
    tracker = hand_tracker.HandTracker(max_num_hands=2, search_interval=100)
    hands = tracker(image)
    assert len(hands) == 2 and search.calls == 2
    assert tracker.n_searches == 1 and tracker.n_beside_searches == 1 and tracker.n_found_beside == 1
    # the second hand as the landmark network reads it on the unpainted frame, not as found
    np.testing.assert_allclose(hands[1].keypoints2d_px, b)
    assert len(tracker(image)) == 2 and search.calls == 2  # both tracked: no search
    # one hand at most: no second search
    single = hand_tracker.HandTracker(max_num_hands=1, search_interval=1)
    assert len(single(image)) == 1 and single.n_beside_searches == 0
    # nothing beside the tracked hand: the second search runs and finds nothing
    alone = SalientSearch([a])
    monkeypatch.setattr(hand_tracker, "MediaPipeHandDetector", lambda **kw: alone)
    lone = hand_tracker.HandTracker(max_num_hands=2, search_interval=1)
    assert len(lone(image)) == 1 and lone.n_beside_searches == 1 and lone.n_found_beside == 0


def test_the_search_beside_a_tracked_hand_backs_off_while_it_finds_nothing(monkeypatch) -> None:
    a, b = upright_hand((200.0, 200.0)), upright_hand((290.0, 220.0))
    search = SalientSearch([a])
    monkeypatch.setattr(hand_tracker, "MediaPipeHandDetector", lambda **kw: search)
    monkeypatch.setattr(hand_tracker, "LandmarkModel", lambda complexity: FakeLandmarks([a, b]))
    image = np.zeros((480, 800, 3), np.uint8)
    tracker = hand_tracker.HandTracker(max_num_hands=2, search_interval=1)
    beside = []
    for _ in range(9):
        assert len(tracker(image)) == 1
        beside.append(tracker.n_beside_searches)
    # every frame searches; the second search runs on every one until BESIDE_PATIENCE in a row found
    # nothing (counted from frame 2: on frame 1 the hand itself was found), then on every BESIDE_BACKOFF-th
    assert tracker.n_searches == 9
    assert hand_tracker.BESIDE_PATIENCE == 3 and hand_tracker.BESIDE_BACKOFF == 4
    assert beside == [1, 2, 3, 4, 4, 4, 4, 5, 5]
    # a hand appears beside the tracked one: found on the next second search that is due, not before
    search.hands = [a, b]
    counts = [len(tracker(image)) for _ in range(3)]
    assert counts == [1, 1, 2] and tracker.n_found_beside == 1
    # backed off again, then the plain search finds the second hand and it is lost again: the number of
    # tracked hands changed, so the second search runs at once (backed off, it would wait 2 more frames)
    search.hands, again = [a], hand_tracker.HandTracker(max_num_hands=2, search_interval=1)
    for _ in range(9):
        again(image)
    search.hands = [b, a]  # the palm detector now sees b first
    assert len(again(image)) == 2 and again.n_found_beside == 0
    again.landmarks = FakeLandmarks([a], reach_px=30.0)
    search.hands = [a]
    before = again.n_beside_searches
    assert len(again(image)) == 1 and again.n_beside_searches == before + 1


def test_crop_tta_recovers_a_known_spread_from_turned_and_zoomed_crops() -> None:
    a, b = upright_hand((200.0, 200.0)), upright_hand((600.0, 200.0), 80.0)
    net = FakeLandmarks([a, b], offset=1.5)
    dets = [HandDetection(a, "right", 0.9), HandDetection(b, "left", 0.8)]
    sig_a, sig_b = crop_tta_sigma(np.zeros((480, 800, 3), np.uint8), dets, net, np.random.default_rng(0), n_views=6)
    np.testing.assert_allclose(sig_a, 1.5)  # +-1.5 px per axis over an even number of views
    np.testing.assert_allclose(sig_b, 1.5)
    assert net.calls == 1 and len(net.rois) == 12  # both hands' views in one call
    for det, views in zip(dets, (net.rois[:6], net.rois[6:])):
        base = roi_from_keypoints(det.keypoints2d_px)
        turn = np.degrees([abs(r.rotation_rad - base.rotation_rad) for r in views])
        zoom = np.array([base.size_px / r.size_px for r in views])
        assert ((turn >= DEFAULT_ROTATION_DEG[0]) & (turn < DEFAULT_ROTATION_DEG[1])).all()
        assert ((zoom >= DEFAULT_SCALE[0]) & (zoom < DEFAULT_SCALE[1])).all()
    # the two hands share one set of views; a seeded generator repeats them
    np.testing.assert_allclose([r.rotation_rad for r in net.rois[:6]], [r.rotation_rad for r in net.rois[6:]])
    again = FakeLandmarks([a, b], offset=1.5)
    crop_tta_sigma(np.zeros((480, 800, 3), np.uint8), dets, again, np.random.default_rng(0), n_views=6)
    assert [r.rotation_rad for r in again.rois] == [r.rotation_rad for r in net.rois]
    assert crop_tta_sigma(np.zeros((4, 4, 3), np.uint8), [], net, np.random.default_rng(0)) == []
    with pytest.raises(ValueError, match="at least 2 views"):
        crop_tta_sigma(np.zeros((4, 4, 3), np.uint8), dets, net, np.random.default_rng(0), n_views=1)
    assert keypoint_sigma_px(np.stack([a, a])).max() == 0.0


def test_landmark_network_matches_mediapipe_video_mode(shared_data: Path) -> None:
    require("mediapipe")
    require("ai_edge_litert")
    from handmotion.observe.landmark_model import LandmarkModel
    from handmotion.observe.mediapipe_detector import MediaPipeHandDetector
    from handmotion.observe.video import iter_frames

    video = shared_data / "videos" / "human_hand_video.mp4"
    if not video.is_file():
        pytest.skip(f"{video} not found")
    net = LandmarkModel(1)
    previous, distances = None, []
    with MediaPipeHandDetector(static_image_mode=False, max_num_hands=1) as mediapipe:
        for frame in itertools.islice(iter_frames(video), 12):
            (det,) = mediapipe(frame.image_rgb)
            if previous is not None:  # MediaPipe tracks this frame from the previous frame's crop too
                out = net(frame.image_rgb, [roi_from_keypoints(previous)])
                distances.append(np.linalg.norm(out.keypoints_px[0] - det.keypoints2d_px, axis=1).mean())
                assert out.presence[0] > 0.9 and out.right_prob[0] == pytest.approx(det.right_prob, abs=0.02)
                np.testing.assert_allclose(out.world_m[0], det.landmarks3d_m, atol=0.01)
            previous = det.keypoints2d_px
    assert np.mean(distances) < 1.0  # pixels, on a hand ~300 px tall in a 1280x720 frame
