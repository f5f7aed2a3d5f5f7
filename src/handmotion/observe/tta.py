"""Keypoint confidence by test-time augmentation (HMP supplementary material).

The detector is run on ``n_views`` randomly warped copies of a frame; the keypoints
found in each view are mapped back to the frame with the inverse warp, and the
spread of a keypoint over the views measures how unsure the detector is about it:

    sigma_j = sqrt((var_x + var_y) / 2)   (per-axis variances over views, ddof 0, pixels)
    confidence_j = clip(1 - sigma_j / gamma, 0, 1)   with gamma = 4 px by default

as in the official implementation (conf = max(0, (4 - sigma) / 4); it does not say
how the two axes combine: here the RMS of the per-axis standard deviations).

Views: rotation by an angle of magnitude uniform in [15, 45) degrees with a random
sign, and scale uniform in [0.9, 1.1), about the mean centroid of the frame's
detected hands (one set of views per frame, shared by its hands, so two hands cost
no more than one), drawn from a seeded generator. A view's detection belongs to
the frame's detection with the nearest keypoint centroid (Hungarian, gated at half
a hand size). Views where a hand is not found are skipped; a hand found in fewer
than 2 views gets no TTA estimate (``None``) and the caller falls back to the
detector's score. The frame's own keypoints stay the un-augmented detection.

The views are independent images: the detector must be in static-image mode.

Crop views (``crop_tta_sigma``, what ``detect`` runs). The whole-frame views above
run the whole detector (palm detector included) per view. The landmark network alone
sees only a crop around the hand (``landmark_model.roi_from_keypoints``), so the same
augmentation is applied to that crop instead: each view is the hand's crop turned by
+-U[15, 45) degrees and zoomed by U[0.9, 1.1) about its centre, cut from the frame and
passed to the landmark network; its keypoints come back in frame pixels. One set of
views per frame, shared by its hands; every view finds its hand (no matching, no
fallback). Rotating a whole frame is not the same perturbation: MediaPipe re-derives an
upright crop from each view's palm detection, so the whole-frame views mostly measure
how the palm detector's crop moves, the crop views how the landmark network responds
to a turned and rescaled hand; docs/speed.md compares the two confidences.
"""

from __future__ import annotations

from typing import Callable, Sequence

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment

from handmotion.constants import TTA_VIEWS
from handmotion.observe.detection import MIN_HAND_SCALE_PX, HandDetection
from handmotion.observe.landmark_model import LandmarkModel, roi_from_keypoints

Detector = Callable[[np.ndarray], Sequence[HandDetection]]

#: Official HMP settings (facts sheet): 11 views, |rotation| in [15, 45) degrees, scale [0.9, 1.1), gamma 4 px.
PAPER_VIEWS = 11
DEFAULT_ROTATION_DEG = (15.0, 45.0)
DEFAULT_SCALE = (0.9, 1.1)
DEFAULT_GAMMA_PX = 4.0
#: A view's detection is matched to a frame detection only within this many hand sizes.
MATCH_GATE = 0.5


def sample_view_angles(
    n_views: int,
    rng: np.random.Generator,
    rotation_deg: tuple[float, float] = DEFAULT_ROTATION_DEG,
    scale: tuple[float, float] = DEFAULT_SCALE,
) -> tuple[np.ndarray, np.ndarray]:
    """(n_views,) rotations in degrees (magnitude U[rotation_deg), random sign) and
    (n_views,) scale factors U[scale)."""
    if n_views < 1:
        raise ValueError(f"n_views must be at least 1, got {n_views}")
    magnitude = rng.uniform(rotation_deg[0], rotation_deg[1], size=n_views)
    sign = rng.choice(np.array([-1.0, 1.0]), size=n_views)
    return sign * magnitude, rng.uniform(scale[0], scale[1], size=n_views)


def sample_view_transforms(
    n_views: int,
    center_px: np.ndarray,
    rng: np.random.Generator,
    rotation_deg: tuple[float, float] = DEFAULT_ROTATION_DEG,
    scale: tuple[float, float] = DEFAULT_SCALE,
) -> np.ndarray:
    """(n_views, 2, 3) affine maps frame pixels -> view pixels: rotation by +-U[rotation_deg)
    degrees and scaling by U[scale) about ``center_px`` (2,)."""
    angles, factors = sample_view_angles(n_views, rng, rotation_deg, scale)
    center = (float(center_px[0]), float(center_px[1]))
    return np.stack([cv2.getRotationMatrix2D(center, float(a), float(s)) for a, s in zip(angles, factors)])


def apply_affine(points_px: np.ndarray, affine: np.ndarray) -> np.ndarray:
    """(..., N, 2) points through a (2, 3) affine map."""
    return points_px @ affine[:, :2].T + affine[:, 2]


def keypoint_sigma_px(keypoints_views_px: np.ndarray) -> np.ndarray:
    """(V, ..., 2) keypoints over V >= 2 views -> (...) spread in pixels,
    sqrt of the mean over x and y of the variance over views (ddof 0)."""
    if keypoints_views_px.shape[0] < 2:
        raise ValueError(f"need keypoints from at least 2 views, got {keypoints_views_px.shape[0]}")
    return np.sqrt(keypoints_views_px.var(axis=0).mean(axis=-1))


def confidence_from_sigma(sigma_px: np.ndarray, gamma_px: float = DEFAULT_GAMMA_PX) -> np.ndarray:
    """Confidence 1 - sigma / gamma, clipped to [0, 1]."""
    if gamma_px <= 0:
        raise ValueError(f"gamma_px must be positive, got {gamma_px}")
    return np.clip(1.0 - np.asarray(sigma_px) / gamma_px, 0.0, 1.0)


def _match(reference: Sequence[HandDetection], candidates: Sequence[np.ndarray]) -> dict[int, int]:
    """reference index -> candidate index, nearest keypoint centroids, gated."""
    if not reference or not candidates:
        return {}
    cost = np.array([[np.linalg.norm(ref.centroid_px - kp.mean(axis=0)) / max(ref.scale_px, MIN_HAND_SCALE_PX)
                      for kp in candidates] for ref in reference])
    rows, cols = linear_sum_assignment(cost)
    return {int(r): int(c) for r, c in zip(rows, cols) if cost[r, c] <= MATCH_GATE}


def tta_keypoint_sigma(
    image_rgb: np.ndarray,
    detections: Sequence[HandDetection],
    detector: Detector,
    rng: np.random.Generator,
    n_views: int = PAPER_VIEWS,
    rotation_deg: tuple[float, float] = DEFAULT_ROTATION_DEG,
    scale: tuple[float, float] = DEFAULT_SCALE,
) -> list[tuple[np.ndarray | None, int]]:
    """Per detection of the frame: (sigma (21,) pixels or None, number of views it was found in).

    Args:
        image_rgb: (H, W, 3) uint8 frame.
        detections: the frame's (un-augmented) detections.
        detector: static-image detector, image -> detections.
        rng: random generator (seed it per frame for reproducibility).
    """
    if not detections:
        return []
    h, w = image_rgb.shape[:2]
    center = np.mean([d.centroid_px for d in detections], axis=0)
    views: list[list[np.ndarray]] = [[] for _ in detections]
    for affine in sample_view_transforms(n_views, center, rng, rotation_deg, scale):
        warped = cv2.warpAffine(image_rgb, affine, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        inverse = cv2.invertAffineTransform(affine)
        found = [apply_affine(d.keypoints2d_px, inverse) for d in detector(warped)]
        for ref, cand in _match(detections, found).items():
            views[ref].append(found[cand])
    return [(keypoint_sigma_px(np.stack(v)) if len(v) >= 2 else None, len(v)) for v in views]


def crop_view_keypoints(
    image_rgb: np.ndarray,
    detections: Sequence[HandDetection],
    landmarks: LandmarkModel,
    rng: np.random.Generator,
    n_views: int = TTA_VIEWS,
) -> np.ndarray:
    """(D, n_views, 21, 2) keypoints in frame pixels that the landmark network finds in
    ``n_views`` crop views of each of the D detections (one set of views per frame; the
    paper's rotation and scale ranges)."""
    angles_deg, factors = sample_view_angles(n_views, rng)
    views = [roi_from_keypoints(d.keypoints2d_px).transformed(float(np.deg2rad(a)), float(f))
             for d in detections for a, f in zip(angles_deg, factors)]
    return landmarks(image_rgb, views).keypoints_px.reshape(len(detections), n_views, 21, 2)


def crop_tta_sigma(
    image_rgb: np.ndarray,
    detections: Sequence[HandDetection],
    landmarks: LandmarkModel,
    rng: np.random.Generator,
    n_views: int = TTA_VIEWS,
) -> list[np.ndarray]:
    """Per detection of the frame: sigma (21,) pixels over ``n_views`` >= 2 crop views
    (``crop_view_keypoints``; see the module docstring).

    Args:
        image_rgb: (H, W, 3) uint8 frame.
        detections: the frame's (un-augmented) detections.
        landmarks: the landmark network.
        rng: random generator (seed it per frame for reproducibility).
    """
    if n_views < 2:
        raise ValueError(f"need at least 2 views, got {n_views}")
    if not detections:
        return []
    return [keypoint_sigma_px(kp) for kp in crop_view_keypoints(image_rgb, detections, landmarks, rng, n_views)]
