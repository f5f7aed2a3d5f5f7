"""Real clips for the video protocol: the shared videos, painted occluders, cached detections.

The video protocol (``video_protocol.py``) runs MediaPipe twice per clip: on the clean
clip (the reference) and on the clip with an occluder painted over one hand. Both are
the expensive part on a CPU, so the per-frame detections (after duplicate suppression,
before tracking) are cached on disk, keyed by the clip, the occluder and the detector
settings; tracking and fitting then rerun from the cache in seconds.

An occluder (``Occluder``) is a filled rectangle, in ``OCCLUDER_RGB``, drawn on the
frames ``first_frame .. last_frame``; per frame its rectangle is the reference (clean)
keypoint box of the covered hand grown by ``OCCLUDER_MARGIN`` of the box's size on
every side (frames where the clean detector missed that hand reuse the nearest
detected box).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np

from handmotion.constants import TTA_VIEWS
from handmotion.io import load_npz, save_npz
from handmotion.observe.detection import HandDetection
from handmotion.observe.video import Frame, iter_frames

#: The shared clips of the protocol, relative to the shared data folder.
VIDEO_CLIPS: tuple[str, ...] = (
    "videos/human_hand_video.mp4",
    *(f"videos/asl/{word}.mkv" for word in
      ("again", "bird", "book", "brother", "eat", "help", "hungry", "learn", "milk", "night")),
)
#: Fill colour of the painted occluders (RGB): a flat mid grey, no hand-like texture.
OCCLUDER_RGB = (120, 120, 120)
#: The occluder's rectangle extends the hand's keypoint box by this fraction of its size per side.
OCCLUDER_MARGIN = 0.25


def clip_name(path: str | os.PathLike) -> str:
    """Short name of a clip: its file stem ('human_hand_video', 'again', ...)."""
    return Path(path).stem


def clip_paths(data_root: Path) -> dict[str, Path]:
    """Short name -> path of every clip of ``VIDEO_CLIPS`` under the shared data folder."""
    return {clip_name(p): Path(data_root) / p for p in VIDEO_CLIPS}


@dataclasses.dataclass(frozen=True)
class Occluder:
    """Filled rectangles ``boxes_px[k] = (x0, y0, x1, y1)`` (pixels) on frames
    ``first_frame + k``, k = 0 .. len(boxes_px) - 1."""

    first_frame: int
    boxes_px: tuple[tuple[float, float, float, float], ...]

    @property
    def last_frame(self) -> int:
        return self.first_frame + len(self.boxes_px) - 1

    def box_at(self, frame: int) -> tuple[float, float, float, float] | None:
        if self.first_frame <= frame <= self.last_frame:
            return self.boxes_px[frame - self.first_frame]
        return None

    def key(self) -> str:
        """Stable text form (for cache keys)."""
        return json.dumps({"first": self.first_frame, "boxes": [[round(v, 1) for v in b] for b in self.boxes_px]})


def occluder_over(boxes_px: np.ndarray, present: np.ndarray, first_frame: int, n_frames: int) -> Occluder:
    """An occluder over one hand on frames ``first_frame .. first_frame + n_frames - 1``.

    Args:
        boxes_px: (T, 4) the hand's reference keypoint box per video frame (x0, y0, x1, y1).
        present: (T,) bool, frames where the reference detected that hand.
        first_frame, n_frames: the covered window (video frame indices).
    """
    detected = np.flatnonzero(present)
    if detected.size == 0:
        raise ValueError("occluder_over: the hand is never detected")
    boxes = []
    for f in range(first_frame, first_frame + n_frames):
        x0, y0, x1, y1 = boxes_px[detected[np.argmin(np.abs(detected - f))]]
        mx, my = OCCLUDER_MARGIN * (x1 - x0), OCCLUDER_MARGIN * (y1 - y0)
        boxes.append((float(x0 - mx), float(y0 - my), float(x1 + mx), float(y1 + my)))
    return Occluder(first_frame, tuple(boxes))


def paint(image_rgb: np.ndarray, box_px: tuple[float, float, float, float]) -> np.ndarray:
    """A copy of an (H, W, 3) uint8 image with the box filled in ``OCCLUDER_RGB``."""
    h, w = image_rgb.shape[:2]
    x0, y0, x1, y1 = box_px
    c0, r0 = max(int(np.floor(x0)), 0), max(int(np.floor(y0)), 0)
    c1, r1 = min(int(np.ceil(x1)), w), min(int(np.ceil(y1)), h)
    out = image_rgb.copy()
    if c1 > c0 and r1 > r0:
        out[r0:r1, c0:c1] = OCCLUDER_RGB
    return out


def painted_frames(path: str | os.PathLike, occluder: Occluder | None) -> Iterator[Frame]:
    """The frames of a video with the occluder painted on (unchanged where it is absent)."""
    for frame in iter_frames(path):
        box = occluder.box_at(frame.index) if occluder is not None else None
        yield frame if box is None else frame._replace(image_rgb=paint(frame.image_rgb, box))


# ---------------------------------------------------------------- detection cache

def _pack(frames: Sequence[Sequence[HandDetection]], times: Sequence[float]) -> dict[str, np.ndarray]:
    dets = [(f, d) for f, ds in enumerate(frames) for d in ds]
    n = len(dets)
    return {
        "times": np.asarray(times, dtype=np.float64),
        "frame": np.array([f for f, _ in dets], dtype=np.int64),
        "keypoints2d_px": np.array([d.keypoints2d_px for _, d in dets]).reshape(n, 21, 2),
        "is_right": np.array([d.side == "right" for _, d in dets], dtype=bool),
        "side_score": np.array([d.side_score for _, d in dets], dtype=np.float64),
        "landmarks3d_m": np.array([d.landmarks3d_m if d.landmarks3d_m is not None else np.full((21, 3), np.nan)
                                   for _, d in dets]).reshape(n, 21, 3),
        "keypoint_confidence": np.array([d.keypoint_confidence if d.keypoint_confidence is not None
                                         else np.full(21, np.nan) for _, d in dets]).reshape(n, 21),
    }


def _unpack(data: dict[str, Any]) -> tuple[list[list[HandDetection]], np.ndarray]:
    times = np.asarray(data["times"], dtype=np.float64)
    frames: list[list[HandDetection]] = [[] for _ in times]
    for k, f in enumerate(np.asarray(data["frame"])):
        world, conf = data["landmarks3d_m"][k], data["keypoint_confidence"][k]
        frames[int(f)].append(HandDetection(
            data["keypoints2d_px"][k], "right" if data["is_right"][k] else "left", float(data["side_score"][k]),
            None if np.isnan(world).any() else world, None if np.isnan(conf).any() else conf))
    return frames, times


def cached_detections(
    path: str | os.PathLike, occluder: Occluder | None, detector_options: dict[str, Any],
    cache_dir: str | os.PathLike | None, progress: bool = False, tta_views: int | None = None,
) -> tuple[list[list[HandDetection]], np.ndarray]:
    """Per-frame detections (``hand_tracker``, duplicates suppressed) of a clip, with
    ``occluder`` painted on, and the (T,) frame times in seconds. ``tta_views``: keypoint
    confidence from that many test-time-augmented views (as ``handmotion fit`` does by
    default); None: the detector's handedness score (the keypoints are the same either
    way). Read from ``cache_dir`` when it holds them for the same clip, occluder and
    settings; computed and stored there otherwise (``cache_dir=None``: always computed,
    nothing stored)."""
    from handmotion.observe.detect import detect_frames
    from handmotion.observe.hand_tracker import TRACKER_ID

    key = json.dumps({"clip": str(Path(path).resolve()), "size": Path(path).stat().st_size, "tracker": TRACKER_ID,
                      "occluder": occluder.key() if occluder else None, "detector": detector_options,
                      **({"tta_views": int(tta_views)} if tta_views else {})}, sort_keys=True)
    file = None
    if cache_dir is not None:
        digest = hashlib.sha1(key.encode()).hexdigest()[:16]
        file = Path(cache_dir) / f"{clip_name(path)}_{'occluded' if occluder else 'clean'}_{digest}.npz"
        if file.is_file():
            return _unpack(load_npz(file)[0])
    frames, times, _, _ = detect_frames(painted_frames(path, occluder), detector_options, tta=bool(tta_views),
                                        tta_views=tta_views or TTA_VIEWS, progress=progress)
    if file is not None:
        file.parent.mkdir(parents=True, exist_ok=True)
        save_npz(file, _pack(frames, times))
    return frames, np.asarray(times, dtype=np.float64)
