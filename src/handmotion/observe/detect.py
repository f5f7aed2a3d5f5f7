"""detect: video (or folder of images) -> one Observations per hand track.

Stages per frame: hand tracking (``hand_tracker``: the landmark network on the
previous frame's crop, MediaPipe's palm detector only where it is needed; tracked hands
that converge onto one are merged) -> optional test-time-augmentation confidence (the landmark
network on turned and zoomed crops, ``tta.crop_tta_sigma``); then over the whole
video: linking into tracks and one handedness per track.

Frames are processed in contiguous chunks, one process per chunk (``workers``); a
chunk's tracker starts with a palm-detector search, so results differ from a
single-process run only where that search replaces tracking at a chunk's first frame.

With ``out_dir`` it writes, atomically (a temporary folder next to ``out_dir``,
renamed at the end, so a failure leaves nothing half-written):

- ``track_<id>.npz``: the track's Observations (``Observations.load``),
- ``keypoints.mp4``: the input with every track's keypoints drawn (colour per track,
  joints grey where confidence is low),
- ``detect_summary.json``: input, settings, per track frames / detected fraction / side.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import logging
import os
import time
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np
import torch
from tqdm import tqdm

from handmotion import __version__
from handmotion.geometry.camera import DEFAULT_HFOV_DEG, check_intrinsics, default_intrinsics
from handmotion.io import atomic_dir, check_output_dir, write_json
from handmotion.observe.detection import HandDetection
from handmotion.constants import MAX_GAP_S, TTA_VIEWS, track_color
from handmotion.observe.chunks import ChunkJob, default_workers, detect_stream, run_chunks
from handmotion.observe.draw import draw_hand
from handmotion.observe.hand_tracker import DEFAULT_SEARCH_INTERVAL
from handmotion.observe.observations import Observations
from handmotion.observe.tracking import Track, decide_side, link_tracks
from handmotion.observe.tta import DEFAULT_GAMMA_PX
from handmotion.observe.video import Frame, Mp4Writer, VideoInfo, iter_frames, probe_video

log = logging.getLogger(__name__)

Intrinsics = np.ndarray | torch.Tensor | Sequence[Sequence[float]] | dict[str, Any] | str | os.PathLike | None


class NoHandsDetected(ValueError):
    """The input holds no hand track (a ValueError, so callers that treat bad input
    alike need nothing special)."""


def resolve_intrinsics(intrinsics: Intrinsics, width: int, height: int) -> tuple[np.ndarray, str]:
    """(3, 3) float64 K and a description of where it came from.

    ``intrinsics``: None (the documented default: principal point at the image centre,
    focal length from a ``DEFAULT_HFOV_DEG`` horizontal field of view), a 3x3 matrix,
    a dict with ``fx, fy, cx, cy`` (optional ``skew``) or ``K``, or the path of a JSON
    file holding either.
    """
    if intrinsics is None:
        K = default_intrinsics(width, height).numpy()
        return K, f"default: principal point at the image centre, horizontal field of view {DEFAULT_HFOV_DEG:g} deg"
    if isinstance(intrinsics, (str, os.PathLike)):
        path = Path(intrinsics)
        if not path.is_file():
            raise FileNotFoundError(f"intrinsics file not found: {path}; give a JSON file with fx, fy, cx, cy or K")
        try:
            content = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise ValueError(f"intrinsics file {path} is not valid JSON: {exc}") from exc
        K, _ = resolve_intrinsics(content, width, height)
        return K, f"file {path}"
    if isinstance(intrinsics, dict):
        if "K" in intrinsics:
            K = np.asarray(intrinsics["K"], dtype=np.float64)
        else:
            missing = [k for k in ("fx", "fy", "cx", "cy") if k not in intrinsics]
            if missing:
                raise ValueError(f"intrinsics dict lacks {missing}; give fx, fy, cx, cy (pixels) or K")
            K = np.array([[intrinsics["fx"], intrinsics.get("skew", 0.0), intrinsics["cx"]],
                          [0.0, intrinsics["fy"], intrinsics["cy"]], [0.0, 0.0, 1.0]], dtype=np.float64)
        source = "given (dict)"
    else:
        K = np.asarray(intrinsics, dtype=np.float64)
        source = "given (matrix)"
    if K.shape != (3, 3):
        raise ValueError(f"intrinsics K: expected shape (3, 3), got {K.shape}")
    check_intrinsics(torch.from_numpy(K), "intrinsics K")
    return K, source


def _check_options(max_hands: int, tta_views: int, tta_gamma_px: float, model_complexity: int,
                   search_interval: int, workers: int | None) -> None:
    if max_hands < 1:
        raise ValueError(f"max_hands must be at least 1, got {max_hands}")
    if tta_views < 2:
        raise ValueError(f"tta_views must be at least 2, got {tta_views}")
    if not tta_gamma_px > 0:
        raise ValueError(f"tta_gamma_px must be positive, got {tta_gamma_px}")
    if model_complexity not in (0, 1):
        raise ValueError(f"model_complexity must be 0 or 1, got {model_complexity}")
    if search_interval < 1:
        raise ValueError(f"search_interval must be at least 1, got {search_interval}")
    if workers is not None and workers < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")


def track_observations(
    track: Track, times: np.ndarray, info: VideoInfo, K: np.ndarray, meta: dict[str, Any]
) -> Observations:
    """The Observations of one track over its span (``times``: (T_video,) seconds)."""
    decision = decide_side(track)
    first, last = track.first_frame, track.last_frame
    T = last - first + 1
    keypoints = np.zeros((T, 21, 2))
    confidence = np.zeros((T, 21))
    present = np.zeros(T, dtype=bool)
    side_score = np.zeros(T)
    landmarks = np.zeros((T, 21, 3))
    for f, det in zip(track.frame_indices, track.detections):
        t = f - first
        keypoints[t] = det.keypoints2d_px
        confidence[t] = det.keypoint_confidence
        present[t] = True
        side_score[t] = det.right_prob if decision.side == "right" else 1.0 - det.right_prob
        if det.landmarks3d_m is not None:
            landmarks[t] = det.landmarks3d_m
    has_3d = all(d.landmarks3d_m is not None for d in track.detections)
    return Observations(
        keypoints2d_px=keypoints, confidence=confidence, present=present, image_size=(info.width, info.height),
        K=K, fps=info.fps, timestamps=times[first : last + 1], side=decision.side, track_id=track.track_id,
        handedness_score=side_score, landmarks3d=landmarks if has_3d else None,
        meta={**meta, "first_frame": first, "last_frame": last, "side_decision": decision.as_dict(),
              "rejected_frames": list(track.rejected_frames)},
    )


def _write_keypoints_video(path: Path, source: Path, fps_arg: float | None, mirror: bool, info: VideoInfo,
                           observations: Sequence[Observations], progress: bool) -> None:
    by_frame: dict[int, list[tuple[Observations, int]]] = {}
    for obs in observations:
        first = obs.meta["first_frame"]
        for t in np.flatnonzero(obs.present):
            by_frame.setdefault(first + int(t), []).append((obs, int(t)))
    n_frames = observations[0].meta["n_video_frames"]
    with Mp4Writer(path, info.fps) as writer:
        frames_in = itertools.islice(iter_frames(source, fps_arg, mirror), n_frames)
        for frame in tqdm(frames_in, total=n_frames, desc="keypoints video", disable=not progress):
            image = frame.image_rgb
            for obs, t in by_frame.get(frame.index, []):
                color = track_color(obs.track_id)
                image = draw_hand(image, obs.keypoints2d_px[t], obs.confidence[t], color, f"{obs.track_id} {obs.side}")
            writer.write(image)


def detect_frames(
    frames_in: Iterable[Frame], detector_options: dict[str, Any], tta: bool, tta_views: int = TTA_VIEWS,
    tta_gamma_px: float = DEFAULT_GAMMA_PX, seed: int = 0, progress: bool = False, n_frames: int | None = None,
) -> tuple[list[list[HandDetection]], list[float], int, int]:
    """Per frame of ``frames_in`` (one video's frames, in order, in this process; the
    tracker of ``hand_tracker`` with ``detector_options``, its keyword arguments): the
    detections (keypoint confidence set) and the time stamp; also the number of tracked
    hands merged as duplicates (``HandTracker.n_merged``) and of frames on which the palm
    detector ran.
    ``n_frames`` only sizes the progress bar."""
    with tqdm(total=n_frames, desc="detect", disable=not progress) as bar:
        result = detect_stream(frames_in, detector_options, tta, tta_views, tta_gamma_px, seed, bar.update)
    return result.frames, result.times, result.n_duplicates, result.n_searches


def detect(
    video: str | os.PathLike,
    out_dir: str | os.PathLike | None = None,
    max_hands: int = 2,
    tta: bool = True,
    tta_views: int = TTA_VIEWS,
    tta_gamma_px: float = DEFAULT_GAMMA_PX,
    model_complexity: int = 1,
    intrinsics: Intrinsics = None,
    mirrored_input: bool = False,
    fps: float | None = None,
    seed: int = 0,
    progress: bool = True,
    overwrite: bool = False,
    min_detection_confidence: float = 0.5,
    max_gap_s: float = MAX_GAP_S,
    keypoints_video: bool = True,
    max_frames: int | None = None,
    workers: int | None = None,
    search_interval: int = DEFAULT_SEARCH_INTERVAL,
) -> list[Observations]:
    """Detect and track hands in a video or a folder of images.

    Args:
        video: video file (anything FFmpeg reads) or folder of png/jpg images.
        out_dir: where to write the tracks, keypoint video and summary (see module
            docstring); None writes nothing. An existing non-empty folder is refused
            unless ``overwrite``.
        max_hands: hands per frame (MediaPipe ``max_num_hands``).
        tta: keypoint confidence by test-time augmentation (``tta_views`` views, clipped
            at ``tta_gamma_px`` pixels); off: the detector's handedness score per frame,
            the same for every joint.
        model_complexity: MediaPipe model, 0 (lite) or 1 (full).
        intrinsics: K (3x3), dict fx/fy/cx/cy, JSON path, or None for the documented
            default (see ``resolve_intrinsics``); recorded in every track's meta.
        mirrored_input: the video is mirrored (selfie): frames are flipped back
            left-right before detection, so sides, keypoints (pixels of the flipped
            frames), landmarks and ``keypoints.mp4`` describe the un-mirrored view.
        fps: frame rate of a folder of images (ignored for videos).
        seed: seeds the TTA views (per frame: ``default_rng([seed, frame_index])``).
        progress: show progress bars.
        min_detection_confidence: MediaPipe palm detector threshold.
        max_gap_s: a track survives detection gaps up to this long.
        keypoints_video: write ``keypoints.mp4`` into ``out_dir``.
        max_frames: process only the first ``max_frames`` frames (None: all).
        workers: detection processes, each on a contiguous chunk of frames (None:
            ``chunks.default_workers``: one per CPU, at most ``chunks.MAX_WORKERS``).
        search_interval: frames between palm-detector searches for further hands while
            fewer than ``max_hands`` are tracked (see ``hand_tracker``).

    Returns:
        One Observations per track, in order of first appearance.

    Raises:
        FileNotFoundError: missing input. ValueError: unreadable input, bad options, or
        no hands detected. FileExistsError: non-empty ``out_dir`` without ``overwrite``.
    """
    _check_options(max_hands, tta_views, tta_gamma_px, model_complexity, search_interval, workers)
    if max_frames is not None and max_frames < 2:
        raise ValueError(f"max_frames must be at least 2, got {max_frames}")
    source = Path(video)
    if out_dir is not None:
        check_output_dir(out_dir, overwrite)  # refuse before minutes of detection
    info = probe_video(source, fps)
    K, k_source = resolve_intrinsics(intrinsics, info.width, info.height)
    tracker_options = dict(max_num_hands=max_hands, model_complexity=model_complexity,
                           min_detection_confidence=min_detection_confidence, search_interval=search_interval)
    started = time.perf_counter()
    n_frames = info.n_frames if max_frames is None else min(max_frames, info.n_frames)
    n_workers = default_workers(n_frames) if workers is None else min(workers, n_frames)
    bounds = np.linspace(0, n_frames, n_workers + 1).round().astype(int)
    jobs = [ChunkJob(source, fps, mirrored_input, int(a), int(b), tracker_options, tta, tta_views, tta_gamma_px, seed)
            for a, b in zip(bounds[:-1], bounds[1:])]
    detected = run_chunks(jobs, progress)
    frames, times, n_duplicates = detected.frames, detected.times, detected.n_duplicates
    elapsed = time.perf_counter() - started
    if len(frames) < n_frames:
        log.warning("%s: read %d of the %d frames its container announces (a truncated or damaged file?); "
                    "going on with the frames read", source, len(frames), n_frames)
    n_detected_frames = sum(bool(f) for f in frames)
    if n_detected_frames == 0:
        raise NoHandsDetected(f"no hands detected in {source} ({len(frames)} frames)")
    tracks = [t for t in link_tracks(frames, np.asarray(times), max_hands=max_hands, max_gap_s=max_gap_s)
              if t.last_frame > t.first_frame]
    if not tracks:
        raise NoHandsDetected(f"no hands detected in {source}: only isolated single detections ({n_detected_frames} frames)")

    settings = {
        "max_hands": max_hands, "tta": tta, "tta_views": tta_views if tta else None,
        "tta_gamma_px": tta_gamma_px if tta else None, "model_complexity": model_complexity,
        "min_detection_confidence": min_detection_confidence, "mirrored_input": mirrored_input,
        "max_gap_s": max_gap_s, "seed": seed, "max_frames": max_frames, "workers": n_workers,
        "search_interval": search_interval, "tta_views_on": "crops of the hand (landmark network)" if tta else None,
        "confidence_source": "tta" if tta else "detector handedness score",
    }
    meta = {
        "source": str(source), "handmotion_version": __version__, "video": dataclasses.asdict(info),
        "n_video_frames": len(frames), "detector": {"name": "mediapipe_hands", **settings},
        "intrinsics_source": k_source,
    }
    times_arr = np.asarray(times)
    observations = [track_observations(t, times_arr, info, K, meta) for t in tracks]
    summary = {
        "input": str(source), "video": dataclasses.asdict(info), "settings": settings, "intrinsics": K.tolist(),
        "intrinsics_source": k_source, "n_frames": len(frames), "frames_announced": info.n_frames, "frames_with_hands": n_detected_frames,
        "duplicates_suppressed": n_duplicates, "palm_detector_frames": detected.n_searches,
        "palm_detections_unconfirmed": detected.n_unconfirmed,
        "palm_detector_frames_beside_tracked": detected.n_beside_searches,
        "hands_found_beside_tracked": detected.n_found_beside,
        "detection_seconds": round(elapsed, 3), "detection_fps": round(len(frames) / elapsed, 2),
        "tracks": [{
            "track_id": o.track_id, "file": f"track_{o.track_id}.npz", "side": o.side,
            "first_frame": o.meta["first_frame"], "last_frame": o.meta["last_frame"], "frames": o.num_frames,
            "detected_fraction": round(o.detected_fraction, 4), "side_decision": o.meta["side_decision"],
        } for o in observations],
    }
    for a, b in itertools.combinations(summary["tracks"], 2):
        if a["side"] == b["side"] and a["first_frame"] <= b["last_frame"] and b["first_frame"] <= a["last_frame"]:
            log.warning("tracks %d and %d overlap in time and are both %s hands; check their side evidence "
                        "(detect_summary.json) if the video shows one person", a["track_id"], b["track_id"], a["side"])
    for entry in summary["tracks"]:
        log.info("track %d: %s hand, frames %d-%d, detected in %.1f%%", entry["track_id"], entry["side"],
                 entry["first_frame"], entry["last_frame"], 100 * entry["detected_fraction"])
    if out_dir is not None:
        with atomic_dir(out_dir, overwrite=overwrite) as tmp:
            for obs in observations:
                obs.save(tmp / f"track_{obs.track_id}.npz")
            if keypoints_video:
                _write_keypoints_video(tmp / "keypoints.mp4", source, fps, mirrored_input, info, observations, progress)
            write_json(tmp / "detect_summary.json", summary)
        log.info("wrote %d track(s) to %s", len(observations), out_dir)
    return observations

