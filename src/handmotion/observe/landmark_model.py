"""MediaPipe's hand landmark network on its own, run on a hand crop (no palm detection).

The legacy ``solutions.hands`` graph runs two networks: a palm detector on the whole
image and, on a rotated square crop around each hand, the landmark network. In video
mode the crop comes from the previous frame's landmarks, but the graph still runs the
palm detector on every frame while it tracks fewer than ``max_num_hands`` hands (one
hand with the default of two: every frame). Here the landmark network (the
``hand_landmark_{lite,full}.tflite`` file that ships inside the mediapipe wheel) is run
directly, through the LiteRT interpreter (``ai-edge-litert``, the TFLite runtime's
successor on PyPI, wheels for Python 3.10-3.13), on crops this module cuts,
so tracking (``hand_tracker``) and test-time-augmentation views (``tta``) pay for the
landmark network only.

The crop follows MediaPipe's ``HandLandmarkLandmarksToRoi`` subgraph:

- rotation: the direction from the wrist to p, p = mean of the middle PIP and the
  midpoint of the index and ring PIPs, turned so that it points up in the crop:
  ``rotation = pi/2 - atan2(-(p_y - w_y), p_x - w_x)`` (image y down; positive rotation
  turns the crop's axes clockwise on the screen);
- extent: the bounding box, in the rotated frame, of the wrist, thumb CMC/MCP/IP and
  the MCP and PIP of the other fingers; centre = the box centre;
- then shifted by -0.1 box heights along the crop's up axis, made square on its long
  side and scaled by 2.

The network sees the crop resized to 224x224 RGB (bilinear, border replicated, values
in [0, 1]) and returns 21 landmarks in crop pixels (x, y, relative z), a hand presence
probability, a handedness probability and 21 world landmarks (metres, hand-centred, in
the crop's rotated frame; rotated back here into the camera-aligned frame).

The tflite file and the interpreter are found when a model is created, never at import.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from handmotion.geometry.checks import check_shape

#: Side of the square network input, pixels.
INPUT_SIZE = 224
#: Landmarks whose rotated bounding box defines the crop: wrist, thumb CMC/MCP/IP, and
#: MCP + PIP of index, middle, ring, pinky (MediaPipe order).
ROI_LANDMARKS = (0, 1, 2, 3, 5, 6, 9, 10, 13, 14, 17, 18)
#: Crop = box made square on its long side, scaled by this, shifted by ROI_SHIFT box heights.
ROI_SCALE = 2.0
ROI_SHIFT = -0.1
_WRIST, _INDEX_PIP, _MIDDLE_PIP, _RING_PIP = 0, 6, 10, 14
_MODEL_FILES = {0: "hand_landmark_lite.tflite", 1: "hand_landmark_full.tflite"}
_INSTALL_HINT = ("install the pinned requirements (`pip install -c constraints.txt -r requirements.txt` "
                 "and `pip install --no-deps -r requirements-mediapipe.txt`, see the Makefile)")


@dataclasses.dataclass(frozen=True)
class HandRoi:
    """A rotated square crop of an image: centre (pixels), side (pixels), rotation
    (radians; the crop's up axis is the image's up axis turned clockwise by it)."""

    center_px: tuple[float, float]
    size_px: float
    rotation_rad: float

    def transformed(self, d_rotation_rad: float = 0.0, zoom: float = 1.0) -> "HandRoi":
        """The same crop turned by ``d_rotation_rad`` more and zoomed in by ``zoom``
        (side divided by it), about its own centre."""
        return HandRoi(self.center_px, self.size_px / zoom, self.rotation_rad + d_rotation_rad)


def _normalize_radians(angle: float) -> float:
    return angle - 2 * math.pi * math.floor((angle + math.pi) / (2 * math.pi))


def roi_from_keypoints(keypoints_px: np.ndarray) -> HandRoi:
    """The crop MediaPipe cuts for the next frame from (21, 2) keypoints in pixels."""
    check_shape(keypoints_px, (21, 2), "keypoints_px")
    kp = np.asarray(keypoints_px, dtype=np.float64)
    wrist = kp[_WRIST]
    toward = ((kp[_INDEX_PIP] + kp[_RING_PIP]) / 2 + kp[_MIDDLE_PIP]) / 2
    rotation = _normalize_radians(math.pi / 2 - math.atan2(-(toward[1] - wrist[1]), toward[0] - wrist[0]))
    pts = kp[list(ROI_LANDMARKS)]
    axis_center = (pts.min(axis=0) + pts.max(axis=0)) / 2
    c, s = math.cos(rotation), math.sin(rotation)
    to_crop = np.array([[c, s], [-s, c]])  # image offsets -> crop axes (rotation by -rotation)
    local = (pts - axis_center) @ to_crop.T
    lo, hi = local.min(axis=0), local.max(axis=0)
    width, height = hi - lo
    center = axis_center + to_crop.T @ ((lo + hi) / 2)
    center = center + to_crop.T @ np.array([0.0, ROI_SHIFT * height])
    return HandRoi((float(center[0]), float(center[1])), float(max(width, height) * ROI_SCALE), float(rotation))


def crop_affine(roi: HandRoi, out_size: int = INPUT_SIZE) -> np.ndarray:
    """(2, 3) affine map image pixels -> crop pixels (``out_size`` square)."""
    k = out_size / roi.size_px
    c, s = math.cos(roi.rotation_rad), math.sin(roi.rotation_rad)
    linear = k * np.array([[c, s], [-s, c]])
    offset = out_size / 2 - linear @ np.asarray(roi.center_px, dtype=np.float64)
    return np.concatenate([linear, offset[:, None]], axis=1)


def landmark_model_path(model_complexity: int) -> Path:
    """The hand landmark .tflite file inside the installed mediapipe package."""
    if model_complexity not in _MODEL_FILES:
        raise ValueError(f"model_complexity must be 0 or 1, got {model_complexity}")
    import importlib.util

    spec = importlib.util.find_spec("mediapipe")
    if spec is None or spec.origin is None:
        raise ImportError(f"mediapipe is needed for the hand landmark model but is not installed; {_INSTALL_HINT}")
    path = Path(spec.origin).parent / "modules" / "hand_landmark" / _MODEL_FILES[model_complexity]
    if not path.is_file():
        raise FileNotFoundError(f"hand landmark model not found at {path}; reinstall mediapipe==0.10.21")
    return path


@dataclasses.dataclass(frozen=True)
class LandmarkResult:
    """The network's output on N crops: ``keypoints_px (N, 21, 2)`` image pixels,
    ``presence (N,)`` and ``right_prob (N,)`` probabilities (the hand as the image shows
    it: MediaPipe's selfie label already swapped), ``world_m (N, 21, 3)`` metres,
    hand-centred, camera-aligned axes."""

    keypoints_px: np.ndarray
    presence: np.ndarray
    right_prob: np.ndarray
    world_m: np.ndarray


class LandmarkModel:
    """Callable ``model(image_rgb, rois) -> LandmarkResult`` on an (H, W, 3) uint8 RGB
    image and a sequence of crops. One interpreter thread (the caller parallelises by
    processes)."""

    def __init__(self, model_complexity: int = 1) -> None:
        path = landmark_model_path(model_complexity)
        try:
            from ai_edge_litert.interpreter import Interpreter
        except ImportError as exc:
            raise ImportError(f"ai-edge-litert is needed for the hand landmark model ({exc}); {_INSTALL_HINT}") from exc
        self.model_complexity = model_complexity
        self._interpreter = Interpreter(str(path), num_threads=1)
        self._interpreter.allocate_tensors()
        self._input = self._interpreter.get_input_details()[0]["index"]
        outputs = {d["name"]: d["index"] for d in self._interpreter.get_output_details()}
        # Output names of the shipped models: landmarks, presence, handedness, world landmarks.
        self._outputs = [outputs[n] for n in ("Identity", "Identity_1", "Identity_2", "Identity_3")]

    def _run(self, crop_rgb: np.ndarray) -> list[np.ndarray]:
        self._interpreter.set_tensor(self._input, crop_rgb[None].astype(np.float32) * (1.0 / 255.0))
        self._interpreter.invoke()
        return [self._interpreter.get_tensor(i).reshape(-1) for i in self._outputs]

    def __call__(self, image_rgb: np.ndarray, rois: Sequence[HandRoi]) -> LandmarkResult:
        if image_rgb.ndim != 3 or image_rgb.shape[2] != 3 or image_rgb.dtype != np.uint8:
            raise ValueError(f"image must be (H, W, 3) uint8 RGB, got {image_rgb.shape} {image_rgb.dtype}")
        n = len(rois)
        keypoints, world = np.zeros((n, 21, 2)), np.zeros((n, 21, 3))
        presence, right_prob = np.zeros(n), np.zeros(n)
        for i, roi in enumerate(rois):
            affine = crop_affine(roi)
            crop = cv2.warpAffine(image_rgb, affine, (INPUT_SIZE, INPUT_SIZE), flags=cv2.INTER_LINEAR,
                                  borderMode=cv2.BORDER_REPLICATE)
            landmarks, flag, handedness, world_local = self._run(crop)
            uv = landmarks.reshape(21, 3)[:, :2].astype(np.float64)
            keypoints[i] = (uv - affine[:, 2]) @ np.linalg.inv(affine[:, :2]).T
            presence[i] = float(flag[0])
            # The handedness output is the probability of MediaPipe's selfie label "Left",
            # i.e. of a right hand as the image shows it (checked against solutions.hands).
            right_prob[i] = float(handedness[0])
            c, s = math.cos(roi.rotation_rad), math.sin(roi.rotation_rad)
            w = world_local.reshape(21, 3).astype(np.float64)
            world[i, :, 0] = c * w[:, 0] - s * w[:, 1]
            world[i, :, 1] = s * w[:, 0] + c * w[:, 1]
            world[i, :, 2] = w[:, 2]
        return LandmarkResult(keypoints, presence, right_prob, world)
