"""Video-mode hand detection that pays for the palm detector only when it needs it.

MediaPipe's own video mode crops each hand from the previous frame's landmarks, but it
runs the palm detector on every frame while it tracks fewer hands than
``max_num_hands`` (with one hand in view and the default of two hands: every frame).
``HandTracker`` keeps the same crop rule (``landmark_model.roi_from_keypoints``) and
runs only the landmark network on tracked hands; the whole MediaPipe pipeline (palm
detection + landmarks, static-image mode) runs on

- the first frame, and every frame while no hand is tracked,
- a frame where a tracked hand is lost (hand presence below ``min_tracking_confidence``),
- every ``search_interval`` frames while fewer than ``max_num_hands`` hands are
  tracked, so a hand entering the view is found within that many frames.

A search's new detections are confirmed by the landmark network on the crop their own
keypoints give (``roi_from_keypoints``, the crop that would track them on the next
frame): one whose hand presence there is below ``min_tracking_confidence`` is dropped
and counted in ``n_unconfirmed``. Tracked hands pass the same presence test on every
frame; without it a palm-detector false positive (on the video protocol's clips mostly
on the painted occluder) enters the tracks for the one frame before tracking drops it
(docs/benchmarks.md, "Confirmed palm detections"). Search detections that are already
tracked are dropped before the confirmation, so they cost no network call.

A hand next to or touching a tracked one is often missed by the palm detector while the
tracked hand is in view (MediaPipe's palm detections of two overlapping hands suppress
each other). So a search that leaves fewer than ``max_num_hands`` hands runs the palm
detector a second time on the frame with the tracked hands painted out
(``paint_out``: each hand's keypoint hull, grown by ``MASK_GROWTH``, filled with
``MASK_RGB``); what it finds is read again by the landmark network on its crop of the
unpainted frame (a hand's fingers cut by the paint would give a hand fragment) and kept
if present there and not a tracked hand (``n_beside_searches``, ``n_found_beside``).
On the shared ASL clips this finds the lower hand of "night" and the palm-to-palm hands
of "book" (docs/video_frontend.md). Where nothing is beside the tracked hands (a one-hand
video) that second search doubles the palm detector's cost, so after
``BESIDE_PATIENCE`` second searches in a row that found nothing, with the same number of
hands tracked, it runs on every ``BESIDE_BACKOFF``-th search frame only, until that
number changes (a hand lost or found).

A search's detections that coincide with a tracked hand (mean keypoint distance below
``DUPLICATE_DISTANCE`` hand sizes) are dropped in favour of the tracked one, as
MediaPipe's graph prefers tracked crops over new palm detections; tracked hands that
converge onto one hand are merged the same way (the one tracked first stays) and
counted in ``n_merged``.

The calls depend on each other: one tracker sees the frames of one video in order.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from handmotion.observe.detection import HandDetection
from handmotion.observe.landmark_model import HandRoi, LandmarkModel, LandmarkResult, roi_from_keypoints
from handmotion.observe.mediapipe_detector import MediaPipeHandDetector
from handmotion.observe.tracking import DUPLICATE_DISTANCE, keypoint_distance

#: Names what this tracker computes; caches of its detections key on it (change it when
#: the detections it gives change).
TRACKER_ID = "landmark-network-tracker-4"
#: Frames between palm-detector searches while fewer than the maximum of hands are tracked.
DEFAULT_SEARCH_INTERVAL = 5
#: The second search paints each tracked hand's keypoint hull out, grown about its mean vertex by this fraction.
MASK_GROWTH = 0.1
#: Colour of that paint (RGB).
MASK_RGB = (120, 120, 120)
#: Second searches in a row that may find nothing before they back off to ...
BESIDE_PATIENCE = 3
#: ... one on every this many search frames (while the number of tracked hands stays the same).
BESIDE_BACKOFF = 4


def paint_out(image_rgb: np.ndarray, hands: list[HandDetection], growth: float = MASK_GROWTH) -> np.ndarray:
    """A copy of the (H, W, 3) uint8 image with each hand's keypoint convex hull, scaled
    by ``1 + growth`` about the hull's mean vertex, filled with ``MASK_RGB``."""
    out = image_rgb.copy()
    for hand in hands:
        hull = cv2.convexHull(hand.keypoints2d_px.astype(np.float32))[:, 0].astype(np.float64)  # (V, 2) px
        centre = hull.mean(axis=0)
        cv2.fillConvexPoly(out, np.round(centre + (hull - centre) * (1.0 + growth)).astype(np.int32), MASK_RGB)
    return out


def _is_new(det: HandDetection, kept: list[HandDetection]) -> bool:
    """``det`` is not one of the hands already in ``kept`` (``DUPLICATE_DISTANCE``)."""
    return all(keypoint_distance(det, other) >= DUPLICATE_DISTANCE for other in kept)


def detection_from_landmarks(out: LandmarkResult, i: int) -> HandDetection:
    """A HandDetection from the landmark network's output ``out`` for its ``i``-th crop
    (keypoints (21, 2) px, world landmarks (21, 3) m, the side from its right-hand probability)."""
    right_prob = float(out.right_prob[i])
    side = "right" if right_prob >= 0.5 else "left"
    return HandDetection(out.keypoints_px[i], side, right_prob if side == "right" else 1.0 - right_prob, out.world_m[i])


class HandTracker:
    """Callable ``tracker(image_rgb) -> list[HandDetection]`` over the frames of one video.

    Args:
        max_num_hands: at most this many hands per frame.
        model_complexity: 0 (lite) or 1 (full), for both networks.
        min_detection_confidence: palm detector threshold of the searches.
        min_tracking_confidence: a tracked hand whose presence probability falls below
            this is lost.
        search_interval: frames between searches while fewer than ``max_num_hands``
            hands are tracked (1: every frame, as MediaPipe's own video mode).
    """

    def __init__(
        self,
        max_num_hands: int = 2,
        model_complexity: int = 1,
        min_detection_confidence: float = 0.5,
        min_tracking_confidence: float = 0.5,
        search_interval: int = DEFAULT_SEARCH_INTERVAL,
    ) -> None:
        if search_interval < 1:
            raise ValueError(f"search_interval must be at least 1, got {search_interval}")
        if not 0.0 <= min_tracking_confidence <= 1.0:
            raise ValueError(f"min_tracking_confidence must lie in [0, 1], got {min_tracking_confidence}")
        self._search = MediaPipeHandDetector(static_image_mode=True, max_num_hands=max_num_hands,
                                             model_complexity=model_complexity,
                                             min_detection_confidence=min_detection_confidence)
        self.landmarks = LandmarkModel(model_complexity)
        self.max_num_hands = max_num_hands
        self.min_tracking_confidence = min_tracking_confidence
        self.search_interval = search_interval
        self._rois: list[HandRoi] = []
        self._since_search = 0
        #: Frames so far on which the palm detector ran.
        self.n_searches = 0
        #: Tracked hands so far that converged onto another tracked hand and were merged.
        self.n_merged = 0
        #: Search detections so far that the landmark network did not confirm (dropped).
        self.n_unconfirmed = 0
        #: Frames so far on which the palm detector also ran with the tracked hands painted out.
        self.n_beside_searches = 0
        #: Hands so far found by those searches (and kept).
        self.n_found_beside = 0
        self._beside_misses = 0  # second searches in a row that found nothing, since the number of hands changed
        self._beside_wait = 0  # search frames since the last second search, once backed off

    def __call__(self, image_rgb: np.ndarray) -> list[HandDetection]:
        tracked: list[HandDetection] = []
        lost = False
        if self._rois:
            out = self.landmarks(image_rgb, self._rois)
            for i in range(len(self._rois)):
                if out.presence[i] < self.min_tracking_confidence:
                    lost = True
                    continue
                det = detection_from_landmarks(out, i)
                if _is_new(det, tracked):
                    tracked.append(det)
                else:
                    self.n_merged += 1
        self._since_search += 1
        if len(tracked) < self.max_num_hands and (not tracked or lost or self._since_search >= self.search_interval):
            self.n_searches += 1
            self._since_search = 0
            found = [d for d in self._search(image_rgb) if _is_new(d, tracked)]
            self._add_new(tracked, self._confirmed(image_rgb, found))
            if tracked and len(tracked) < self.max_num_hands and self._beside_due():
                self._search_beside(image_rgb, tracked)
        if len(tracked) != len(self._rois):  # a hand lost or found: the second search starts afresh
            self._beside_misses = self._beside_wait = 0
        self._rois = [roi_from_keypoints(d.keypoints2d_px) for d in tracked]
        return tracked

    def _beside_due(self) -> bool:
        """Whether this search frame runs the second search: always until ``BESIDE_PATIENCE``
        of them in a row found nothing since the number of tracked hands last changed, then
        on every ``BESIDE_BACKOFF``-th search frame (module docstring)."""
        if self._beside_misses < BESIDE_PATIENCE:
            return True
        self._beside_wait = (self._beside_wait + 1) % BESIDE_BACKOFF
        return self._beside_wait == 0

    def _search_beside(self, image_rgb: np.ndarray, tracked: list[HandDetection]) -> None:
        """Add to ``tracked`` the hands the palm detector finds with the ``tracked`` ones
        painted out (module docstring), as the landmark network reads them on the unpainted frame."""
        self.n_beside_searches += 1
        found = [d for d in self._search(paint_out(image_rgb, tracked)) if _is_new(d, tracked)]
        added = self._add_new(tracked, self._confirmed(image_rgb, found, reread=True))
        self.n_found_beside += added
        self._beside_misses = 0 if added else self._beside_misses + 1

    def _add_new(self, tracked: list[HandDetection], found: list[HandDetection]) -> int:
        """Append to ``tracked`` the detections of ``found`` that are not tracked hands, up to
        ``max_num_hands`` in all; returns how many were appended."""
        before = len(tracked)
        for det in found:
            if len(tracked) < self.max_num_hands and _is_new(det, tracked):
                tracked.append(det)
        return len(tracked) - before

    def _confirmed(self, image_rgb: np.ndarray, found: list[HandDetection], reread: bool = False) -> list[HandDetection]:
        """The detections of ``found`` whose own crop holds a hand for the landmark network
        (presence at least ``min_tracking_confidence``); the others counted in ``n_unconfirmed``.
        ``reread``: the kept ones as the landmark network reads them on that crop (else as found)."""
        if not found:
            return []
        out = self.landmarks(image_rgb, [roi_from_keypoints(d.keypoints2d_px) for d in found])
        kept = [(detection_from_landmarks(out, i) if reread else d)
                for i, d in enumerate(found) if out.presence[i] >= self.min_tracking_confidence]
        self.n_unconfirmed += len(found) - len(kept)
        return kept

    @property
    def settings(self) -> dict[str, Any]:
        return {**self._search.settings, "static_image_mode": False, "tracker": "landmark network on the previous crop",
                "min_tracking_confidence": self.min_tracking_confidence, "search_interval": self.search_interval,
                "search_detections": "confirmed by the landmark network on their own crop",
                "search_beside_tracked": f"again with the tracked hands painted out (hull grown by {MASK_GROWTH:g}), "
                                         "what it finds re-read by the landmark network; after "
                                         f"{BESIDE_PATIENCE} such searches in a row without a find, on one search "
                                         f"frame in {BESIDE_BACKOFF} until the number of tracked hands changes"}

    def close(self) -> None:
        self._search.close()

    def __enter__(self) -> "HandTracker":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
