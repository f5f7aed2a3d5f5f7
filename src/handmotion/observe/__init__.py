"""handmotion.observe: video reading, MediaPipe detection, test-time-augmentation
confidence, tracking and handedness, and Observations (the one evidence container).

Submodules are imported on first use, so ``import handmotion.observe`` stays cheap
(and never imports mediapipe). The orchestration function is reached as
``handmotion.observe.detect.detect`` (or ``hm.detect``): it shares its name with its
module, so the package does not re-export it (``from handmotion.observe import detect``
would hand back the module once the module has been imported).
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS: dict[str, str] = {
    "Observations": "handmotion.observe.observations",
    "VideoInfo": "handmotion.observe.video",
    "Frame": "handmotion.observe.video",
    "Mp4Writer": "handmotion.observe.video",
    "iter_frames": "handmotion.observe.video",
    "probe_video": "handmotion.observe.video",
    "rotate_image": "handmotion.observe.video",
    "HandDetection": "handmotion.observe.detection",
    "MediaPipeHandDetector": "handmotion.observe.mediapipe_detector",
    "Track": "handmotion.observe.tracking",
    "SideDecision": "handmotion.observe.tracking",
    "chirality_score": "handmotion.observe.tracking",
    "decide_side": "handmotion.observe.tracking",
    "link_tracks": "handmotion.observe.tracking",
    "suppress_duplicates": "handmotion.observe.tracking",
    "HandTracker": "handmotion.observe.hand_tracker",
    "LandmarkModel": "handmotion.observe.landmark_model",
    "tta_keypoint_sigma": "handmotion.observe.tta",
    "crop_tta_sigma": "handmotion.observe.tta",
    "confidence_from_sigma": "handmotion.observe.tta",
    "resolve_intrinsics": "handmotion.observe.detect",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'handmotion.observe' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS])
