"""Fitted hand meshes drawn over video frames: one frame (``render_overlay``) or a whole
video (``write_overlay_video``), optionally beside a panel of the raw detected keypoints.

Each track gets a colour from a colour-blind-safe palette (Okabe and Ito, "Color
Universal Design", 2008), its mesh shaded and blended semi-transparently over the
frame by the software rasteriser (:mod:`handmotion.render.raster`). A track may
cover only part of the video: its motion frame ``t`` is shown on video frame
``frame_indices[t]`` (default: ``motion.meta["frame_offset"]`` or
``motion.meta["first_frame"]``, else 0, plus ``t``).
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from typing import Iterable, Iterator, Sequence

import numpy as np
import torch
from tqdm.auto import tqdm

from handmotion.hand.layer import HandModel
from handmotion.motion.motion import HandMotion
from handmotion.constants import track_color
from handmotion.observe.draw import draw_hand
from handmotion.observe.observations import Observations
from handmotion.observe.video import Frame, Mp4Writer, iter_frames, probe_video
from handmotion.render.raster import ArrayLike, Shading, composite, rasterize, scale_intrinsics, shade

log = logging.getLogger(__name__)

#: Default opacity of the rendered meshes.
DEFAULT_ALPHA = 0.7
#: Motion frames posed per hand-model call while writing a video.
_POSE_CHUNK = 64
#: Overlay videos rasterise the meshes at most this many pixels along the frame's long
#: side (1280x720 frames: at half resolution) and resample them onto the frame.
RENDER_MAX_SIDE_PX = 640
#: libx264 preset of overlay videos (docs/speed.md: about 3x faster than veryfast, files about 3x larger).
OVERLAY_PRESET = "ultrafast"


def render_scale_for(width: int, height: int, max_side_px: int = RENDER_MAX_SIDE_PX) -> float:
    """Rasterisation scale for a width x height frame: at most ``max_side_px`` on the long side, never above 1."""
    return min(1.0, max_side_px / max(width, height))


def motion_frame_indices(motion: HandMotion) -> np.ndarray:
    """(T,) int64 video frame of each motion frame: ``meta["frame_offset"]`` (or
    ``meta["first_frame"]``, else 0) plus 0..T-1."""
    offset = motion.meta.get("frame_offset", motion.meta.get("first_frame", 0))
    return int(offset) + np.arange(motion.num_frames, dtype=np.int64)


def render_overlay(
    frame_rgb: np.ndarray,
    meshes: Sequence[tuple[ArrayLike, ArrayLike, tuple[int, int, int]]],
    K: ArrayLike,
    alpha: float = DEFAULT_ALPHA,
    shading: Shading = Shading(),
    cull_backfaces: bool = True,
    antialias: bool = True,
    render_scale: float = 1.0,
) -> np.ndarray:
    """Draw meshes over a frame.

    Args:
        frame_rgb: (H, W, 3) uint8 RGB frame (not modified).
        meshes: list of (vertices_cam (V, 3) metres in the camera frame, faces (F, 3),
            colour RGB 0..255); one shared z-buffer, so nearer hands hide farther ones.
        K: (3, 3) intrinsics of the frame's camera.
        alpha: mesh opacity in [0, 1].
        shading, cull_backfaces, antialias: see :mod:`handmotion.render.raster`.
        render_scale: rasterise and shade at this fraction of the frame's resolution
            (0 < scale <= 1) and resample onto the frame (``raster.composite``).

    Returns:
        (H, W, 3) uint8 RGB frame with the shaded meshes blended in.
    """
    if frame_rgb.ndim != 3 or frame_rgb.shape[2] != 3:
        raise ValueError(f"frame must be (H, W, 3) RGB, got shape {frame_rgb.shape}")
    if not 0.0 < render_scale <= 1.0:
        raise ValueError(f"render_scale must lie in (0, 1], got {render_scale}")
    height, width = frame_rgb.shape[:2]
    size = (max(1, round(width * render_scale)), max(1, round(height * render_scale)))
    if size != (width, height):
        K = scale_intrinsics(K, size[0] / width, size[1] / height)
    fragments = rasterize([(v, f) for v, f, _ in meshes], K, size, cull_backfaces)
    shaded = shade(fragments, np.array([c for _, _, c in meshes], dtype=np.float64).reshape(-1, 3), shading)
    return composite(frame_rgb, fragments, shaded, alpha, antialias)


@dataclass(frozen=True)
class OverlayTrack:
    """One hand track to draw: its motion, the hand model of the same side, an RGB
    colour (None: the palette colour of its ``motion.meta["track_id"]``, else of its
    position in the list) and ``frame_indices
    (T,)``, the video frame of each motion frame (None: ``motion_frame_indices``)."""

    motion: HandMotion
    model: HandModel
    color_rgb: tuple[int, int, int] | None = None
    frame_indices: np.ndarray | None = None


class _TrackMeshes:
    """Vertices of one track by video frame, posed lazily in chunks (frames come in order)."""

    def __init__(self, track: OverlayTrack) -> None:
        self.track = track
        indices = motion_frame_indices(track.motion) if track.frame_indices is None else track.frame_indices
        indices = np.asarray(indices, dtype=np.int64).reshape(-1)
        if len(indices) != track.motion.num_frames:
            raise ValueError(f"frame_indices: expected {track.motion.num_frames} entries (one per motion frame), "
                             f"got {len(indices)}")
        self.by_video_frame = {int(f): t for t, f in enumerate(indices)}
        self.faces = track.model.faces.cpu().numpy()
        self._chunk_start = -1
        self._chunk: np.ndarray | None = None

    def vertices(self, video_frame: int) -> np.ndarray | None:
        t = self.by_video_frame.get(video_frame)
        if t is None:
            return None
        start = t - t % _POSE_CHUNK
        if start != self._chunk_start:
            motion = self.track.motion[start : min(start + _POSE_CHUNK, self.track.motion.num_frames)]
            with torch.no_grad():
                self._chunk = motion.vertices(self.track.model).cpu().numpy()
            self._chunk_start = start
        return self._chunk[t - start]


def _keypoint_panel(frame_rgb: np.ndarray, video_frame: int, observations: Sequence[Observations],
                    colors: Sequence[tuple[int, int, int]]) -> np.ndarray:
    panel = frame_rgb
    for obs, color in zip(observations, colors):
        t = video_frame - int(obs.meta.get("first_frame", 0))
        if 0 <= t < obs.num_frames and obs.present[t]:
            panel = draw_hand(panel, obs.keypoints2d_px[t], obs.confidence[t], color, f"{obs.side} {obs.track_id}")
    return panel


def _frames(video: str | os.PathLike | Iterable[np.ndarray | Frame], fps: float | None) -> Iterator[np.ndarray]:
    source = iter_frames(video, fps=fps) if isinstance(video, (str, os.PathLike)) else video
    for frame in source:
        yield frame.image_rgb if isinstance(frame, Frame) else frame


def write_overlay_video(
    video: str | os.PathLike | Iterable[np.ndarray | Frame],
    tracks: Sequence[OverlayTrack | tuple],
    K: ArrayLike,
    out_path: str | os.PathLike,
    side_by_side: bool = False,
    observations: Sequence[Observations] | None = None,
    fps: float | None = None,
    alpha: float = DEFAULT_ALPHA,
    progress: bool = True,
    render_scale: float | None = None,
) -> int:
    """Write an mp4 of the video with every track's fitted mesh drawn over it.

    Args:
        video: a video file / image folder path (read with ``iter_frames``) or an
            iterable of (H, W, 3) uint8 RGB frames (or ``Frame`` tuples).
        tracks: ``OverlayTrack`` or tuples (motion, model[, colour[, frame_indices]]).
        K: (3, 3) intrinsics.
        out_path: the .mp4 to write (atomically).
        side_by_side: put a panel with the raw detected keypoints of
            ``observations`` (or the plain frame without them) left of the overlay.
        observations: per-track evidence for the keypoint panel; observation i is
            drawn in track i's colour (its track id's beyond the tracks), on video
            frames ``meta["first_frame"]`` onwards.
        fps: frame rate of an image folder or of an iterable of frames (required for those);
            a video file is written at its own rate.
        alpha: mesh opacity.
        progress: show a progress bar.
        render_scale: see ``render_overlay`` (None: ``render_scale_for`` the frame size).

    Returns:
        The number of frames written: one per input frame, at the input's rate.
    """
    tracks = [t if isinstance(t, OverlayTrack) else OverlayTrack(*t) for t in tracks]
    colors = [t.color_rgb or track_color(int(t.motion.meta.get("track_id", i))) for i, t in enumerate(tracks)]
    observations = list(observations or [])
    panel_colors = colors + [track_color(o.track_id) for o in observations[len(colors):]]
    total = None
    if isinstance(video, (str, os.PathLike)):
        info = probe_video(video, fps=fps)  # fps: needed for a folder of images
        fps = info.fps
        total = info.n_frames
    elif fps is None:
        raise ValueError("fps is required when video is an iterable of frames; pass the source video's frame rate")
    meshes = [_TrackMeshes(t) for t in tracks]
    scale = render_scale  # None: from the first frame's size (one video, one size)
    with Mp4Writer(out_path, fps, preset=OVERLAY_PRESET) as writer:
        for index, frame in enumerate(tqdm(_frames(video, fps), total=total, desc="overlay", unit="frame",
                                           disable=not progress, leave=False)):
            drawn = [(v, m.faces, c) for m, c in zip(meshes, colors) if (v := m.vertices(index)) is not None]
            scale = render_scale_for(frame.shape[1], frame.shape[0]) if scale is None else scale
            image = render_overlay(frame, drawn, K, alpha, render_scale=scale)
            if side_by_side:
                image = np.concatenate([_keypoint_panel(frame, index, observations, panel_colors), image], axis=1)
            writer.write(image)
        written = writer.frames_written
    log.info("wrote %s: %d frames at %.3f fps, %d tracks", out_path, written, fps, len(tracks))
    return written
