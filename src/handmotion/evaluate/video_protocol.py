"""The video protocol (issue 12): real clips, a painted occluder, the fit against the clean clip.

Per clip of ``VIDEO_CLIPS`` (shared data folder):

1. MediaPipe (video mode, no TTA) on the clean clip, tracked (``link_tracks``): the
   reference, one ``RefHand`` per clean track (physical hand).
2. An occluder (``video_clips.Occluder``) painted over the hand with the most detections
   for ``COVER_S`` seconds (shortened to leave ``COVER_MARGIN_FRAMES`` detected frames of
   the hand's span on either side, never under ``MIN_COVER_S``), centred on the middle of
   its detected frames.
3. MediaPipe on the occluded clip, with keypoint confidence from ``TTA_VIEWS``
   test-time-augmented views as ``handmotion fit`` gives it by default
   (``VideoSettings.tta_views``), tracked the same way; every track of at least
   ``MIN_FIT_FRAMES`` frames fitted (``hm.fit``, the chosen preset, shipped prior,
   built-in hand, default intrinsics), its joints projected into the image.
4. ``video_scores.score_clip``: covered-frame error beside interpolation, open-frame
   alignment, tracks per hand, double / phantom frames, wrist jumps, finger flexion.

Detections are cached (``video_clips.cached_detections``); tracking and fitting rerun.
Tuning used ``TUNE_CLIPS``; the reported table pools ``REPORT_CLIPS``.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch

from handmotion import __version__
from handmotion.constants import MAX_GAP_S, TTA_VIEWS
from handmotion.evaluate.tables import Column, markdown_table, write_results
from handmotion.evaluate.video_clips import (
    Occluder,
    cached_detections,
    clip_name,
    clip_paths,
    occluder_over,
)
from handmotion.evaluate.video_scores import MIN_JERK_PEAK, FitHand, RefHand, flexion_correlation, score_clip
from handmotion.hand import HandModel
from handmotion.hand.joints import OPENPOSE_JOINT_NAMES
from handmotion.observe.detection import HandDetection
from handmotion.observe.observations import Observations
from handmotion.observe.tracking import MIN_FIT_FRAMES, Track, link_tracks

log = logging.getLogger(__name__)

#: Occluder duration (seconds) and the shortest one allowed.
COVER_S = 1.0
MIN_COVER_S = 0.5
#: Frames of the covered hand's span kept open before and after the occluder.
COVER_MARGIN_FRAMES = 4
#: Clips whose numbers guided the tracking changes, and the held-out clips the table reports.
TUNE_CLIPS = ("again", "bird", "book", "brother", "eat")
REPORT_CLIPS = ("help", "hungry", "learn", "milk", "night", "human_hand_video")
DETECTOR_OPTIONS = {"max_num_hands": 2, "model_complexity": 1, "min_detection_confidence": 0.5}
Linker = Callable[[Sequence[Sequence[HandDetection]], np.ndarray], list[Track]]


@dataclasses.dataclass(frozen=True)
class VideoSettings:
    """What one run of the protocol does: ``clips`` (names from ``VIDEO_CLIPS``), the fit
    ``preset`` and the TTA views of the occluded clip's keypoint confidence (None: the
    detector's handedness score)."""

    clips: tuple[str, ...] = TUNE_CLIPS + REPORT_CLIPS
    preset: str = "default"
    tta_views: int | None = TTA_VIEWS


QUICK = VideoSettings(clips=("hungry",), preset="fast")


def _linker(frames, times) -> list[Track]:
    return link_tracks(frames, times, max_hands=DETECTOR_OPTIONS["max_num_hands"], max_gap_s=MAX_GAP_S)


def _reference(tracks: Sequence[Track], n: int) -> list[RefHand]:
    refs = []
    for t in tracks:
        kp, present = np.zeros((n, 21, 2)), np.zeros(n, dtype=bool)
        score, world = np.zeros(n), np.full((n, 21, 3), np.nan)
        for f, d in zip(t.frame_indices, t.detections):
            kp[f], present[f], score[f] = d.keypoints2d_px, True, d.side_score
            if d.landmarks3d_m is not None:
                world[f] = d.landmarks3d_m
        refs.append(RefHand(kp, present, score, world))
    return refs


def cover_window(ref: RefHand, fps: float) -> tuple[int, int] | None:
    """(first frame, number of frames) of the occluder over ``ref``, or None when its span
    cannot hold ``MIN_COVER_S`` with the margins."""
    frames = np.flatnonzero(ref.present)
    first, last = int(frames[0]) + COVER_MARGIN_FRAMES, int(frames[-1]) - COVER_MARGIN_FRAMES
    length = min(int(round(COVER_S * fps)), last - first + 1)
    if length < int(round(MIN_COVER_S * fps)):
        return None
    centre = int(np.median(frames))
    start = int(np.clip(centre - length // 2, first, last - length + 1))
    return start, length


def observe_tracks(path: Path, tracks: Sequence[Track], times: np.ndarray) -> tuple[np.ndarray, list[Observations]]:
    """(3, 3) intrinsics K (px; the clip's defaults, as ``handmotion fit`` uses) and each
    track's Observations, as ``hm.fit`` receives them; ``times`` (n,) s of the clip."""
    from handmotion.observe.detect import resolve_intrinsics, track_observations
    from handmotion.observe.video import probe_video

    info = probe_video(path)
    K, _ = resolve_intrinsics(None, info.width, info.height)
    return K, [track_observations(track, times, info, K, {"source": str(path)}) for track in tracks]


def protocol_models() -> dict[str, HandModel]:
    """The hand models the protocol fits with: the built-in right hand and its mirror."""
    from handmotion.hand import load_hand_model, mirror_hand_model

    right = load_hand_model("openhand", side="right")
    return {"right": right, "left": mirror_hand_model(right)}


def _fit_hands(tracks: Sequence[Track], times: np.ndarray, path: Path, config, models, prior,
               n: int) -> tuple[list[FitHand], list[dict[str, Any]]]:
    from handmotion.fit import fit
    from handmotion.geometry.camera import project_points

    K, observations = observe_tracks(path, tracks, times)
    hands, notes = [], []
    for track, obs in zip(tracks, observations):
        if obs.num_frames < MIN_FIT_FRAMES:
            notes.append({"track": track.track_id, "skipped": f"shorter than {MIN_FIT_FRAMES} frames"})
            continue
        res = fit(obs, prior=prior, config=config, model=models["right"])
        with torch.no_grad():
            joints = res.motion.to(torch.float32).joints(models[res.motion.side]).double()
        kp = project_points(joints, torch.tensor(K)).numpy()
        span = slice(track.first_frame, track.last_frame + 1)
        full_kp, full_j = np.zeros((n, 21, 2)), np.zeros((n, 21, 3))
        drawn, detected, det_px = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool), np.zeros((n, 21, 2))
        full_kp[span], full_j[span], drawn[span] = kp, joints.numpy(), True
        for f, d in zip(track.frame_indices, track.detections):
            detected[f], det_px[f] = True, d.keypoints2d_px
        hands.append(FitHand(full_kp, full_j, drawn, detected, det_px))
        notes.append({"track": track.track_id, "side": obs.side, "frames": [track.first_frame, track.last_frame],
                      "detected": len(track.frame_indices), "outliers_rejected": len(track.rejected_frames)})
    return hands, notes


def _fps(times: np.ndarray) -> float:
    """Mean frame rate (1/s) of (n,) frame times in seconds."""
    return float((len(times) - 1) / (times[-1] - times[0]))


@dataclasses.dataclass(frozen=True)
class CoveredClip:
    """One clip as the protocol sees it: ``times`` (n,) s, the clean clip's ``refs``, the
    covered hand ``target`` (index into ``refs``), the occluder's ``window`` (first frame,
    frames) and ``occluder``, and the occluded clip's detections ``occluded`` (n lists)."""

    times: np.ndarray
    refs: list[RefHand]
    target: int
    window: tuple[int, int]
    occluder: Occluder
    occluded: list[list[HandDetection]]

    @property
    def frames(self) -> int:
        return len(self.times)

    @property
    def fps(self) -> float:
        return _fps(self.times)

    def tracks(self, linker: Linker = _linker) -> list[Track]:
        """The occluded clip's tracks (``linker``: the tracker)."""
        return linker(self.occluded, self.times)

    @property
    def boxes(self) -> dict[int, tuple[float, float, float, float]]:
        """Frame -> the occluder's box (x0, y0, x1, y1) px on it."""
        return {self.occluder.first_frame + k: b for k, b in enumerate(self.occluder.boxes_px)}


def covered_clip(path: Path, cache_dir: str | os.PathLike | None, tta_views: int | None,
                 progress: bool = False) -> CoveredClip | str:
    """Steps 1-3 of the protocol up to the fit for one clip (detections cached), or why the
    clip is skipped."""
    clean, times = cached_detections(path, None, DETECTOR_OPTIONS, cache_dir, progress)
    refs = _reference(_linker(clean, times), len(clean))
    if not refs:
        return "no hand in the clean clip"
    target = int(np.argmax([r.present.sum() for r in refs]))
    window = cover_window(refs[target], _fps(times))
    if window is None:
        return "no hand track long enough for a 0.5 s cover"
    kp = refs[target].keypoints2d_px
    occluder = occluder_over(np.concatenate([kp.min(1), kp.max(1)], -1), refs[target].present, *window)
    occluded, _ = cached_detections(path, occluder, DETECTOR_OPTIONS, cache_dir, progress, tta_views)
    return CoveredClip(times, refs, target, window, occluder, occluded)


def fit_clip(path: Path, clip: CoveredClip, config, models, prior,
             linker: Linker = _linker) -> tuple[list[FitHand], list[dict[str, Any]]]:
    """Every track of the occluded clip fitted and projected (step 3)."""
    return _fit_hands(clip.tracks(linker), clip.times, path, config, models, prior, clip.frames)


def run_clip(path: Path, config, models, prior, cache_dir: str | os.PathLike | None, tta_views: int | None,
             linker: Linker = _linker, progress: bool = False) -> dict[str, Any]:
    """Every score of one clip (``video_scores.score_clip``) plus what was run. ``linker``
    tracks the occluded clip (the reference always uses ``link_tracks``); ``tta_views``:
    the occluded clip's keypoint confidence (``video_clips.cached_detections``)."""
    clip = covered_clip(path, cache_dir, tta_views, progress)
    if isinstance(clip, str):
        return {"clip": clip_name(path), "skipped": clip}
    t0 = time.perf_counter()
    fits, notes = fit_clip(path, clip, config, models, prior, linker)
    scores = score_clip(clip.refs, fits, clip.boxes)
    first, frames = clip.window
    return {"clip": clip_name(path), "frames": clip.frames, "fps": round(clip.fps, 3), "covered_hand": clip.target,
            "cover": {"first_frame": first, "frames": frames, "seconds": round(frames / clip.fps, 3)},
            "tracks": notes, "fit_seconds": round(time.perf_counter() - t0, 2), **scores}


def _mean(values: Sequence[float]) -> float | None:
    return float(np.mean(values)) if len(values) else None


def summarize(clips: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Pooled scores over clips (every covered / open frame counts once)."""
    done = [c for c in clips if "skipped" not in c]
    cov_fit = [e for c in done for e in c["covered_fit"]]
    cov_int = [e for c in done for e in c["covered_interp"]]
    cov_own = [e for c in done for e in c["covered_own_interp"]]
    open_err = [e for c in done for e in c["open"]]
    evidence = [e for c in done for e in c["open_vs_evidence"]]
    per_kp = [np.array(c["open_per_keypoint"]) * len(c["open"]) for c in done if c["open_per_keypoint"] is not None]
    flex_fit = np.array([r for c in done for r in c["flexion_fit"]]).reshape(-1, 5)
    flex_ref = np.array([r for c in done for r in c["flexion_ref"]]).reshape(-1, 5)
    jumps = [j for c in done for j in c["jumps"]]
    corr = flexion_correlation(flex_fit, flex_ref)
    finite = [v for v in corr.values() if v is not None]
    return {
        "clips": [c["clip"] for c in done],
        "covered_fit": _mean(cov_fit), "covered_interp": _mean(cov_int),
        "covered_ratio": (_mean(cov_fit) / _mean(cov_int)) if cov_fit and cov_int else None,
        "covered_own_interp": _mean(cov_own),
        "covered_own_ratio": (_mean(cov_fit) / _mean(cov_own)) if cov_fit and cov_own else None,
        "covered_frames": len(cov_fit), "covered_missing_frames": sum(c["covered_missing_frames"] for c in done),
        "open": _mean(open_err), "open_median": float(np.median(open_err)) if open_err else None,
        "open_frames": len(open_err), "open_vs_evidence": _mean(evidence),
        "open_per_keypoint": (np.sum(per_kp, axis=0) / len(open_err)).tolist() if per_kp else None,
        "clips_one_track_per_hand": sum(all(k == 1 for k in c["tracks_per_hand"]) and c["tracks_without_hand"] == 0
                                        for c in done),
        "max_tracks_per_hand": max((max(c["tracks_per_hand"]) for c in done), default=None),
        "tracks_without_hand": sum(c["tracks_without_hand"] for c in done),
        "double_frames": sum(c["double_frames"] for c in done),
        "phantom_frames": sum(c["phantom_frames"] for c in done),
        "max_jump_excess": max((j["fit"] - j["reference"] for j in jumps), default=None),
        "hands_jump_above_reference": sum(j["fit"] > j["reference"] for j in jumps), "fitted_hands": len(jumps),
        "hands_faster_than_allowed": sum((j["excess_over_allowed"] or 0.0) > 0 for j in jumps),
        "max_excess_over_allowed": max((j["excess_over_allowed"] for j in jumps if j["excess_over_allowed"] is not None),
                                       default=None),
        "flexion_correlation": corr, "flexion_correlation_mean": _mean(finite),
    }


CLIP_COLUMNS = (
    Column("hands", "hands (clean)", "{:d}"), Column("fitted_tracks", "fitted tracks", "{:d}"),
    Column("covered_fit", "covered: fit"), Column("covered_interp", "covered: interp."),
    Column("covered_own_interp", "covered: own evidence interp."),
    Column("open", "open: fit"), Column("double_frames", "double frames", "{:d}"),
    Column("phantom_frames", "phantom frames", "{:d}"), Column("jump_fit", "max jump: fit"),
    Column("jump_ref", "max jump: ref."),
)


def _clip_row(c: dict[str, Any]) -> dict[str, Any]:
    if "skipped" in c:
        return {"label": c["clip"], "skipped": c["skipped"]}
    return {"label": c["clip"], "hands": c["hands"], "fitted_tracks": c["fitted_tracks"],
            "covered_fit": _mean(c["covered_fit"]), "covered_interp": _mean(c["covered_interp"]),
            "covered_own_interp": _mean(c["covered_own_interp"]),
            "open": _mean(c["open"]), "double_frames": c["double_frames"], "phantom_frames": c["phantom_frames"],
            "jump_fit": max((j["fit"] for j in c["jumps"]), default=None),
            "jump_ref": max((j["reference"] for j in c["jumps"]), default=None)}


def _worst_keypoints(per_keypoint: list[float] | None, k: int = 3) -> str:
    if per_keypoint is None:
        return "-"
    order = np.argsort(per_keypoint)[::-1][:k]
    return ", ".join(f"{OPENPOSE_JOINT_NAMES[i]} {per_keypoint[i]:.3f}" for i in order)


def _fmt(v: Any, spec: str = "{:.3f}") -> str:
    return "-" if v is None else spec.format(v)


def render_markdown(report: dict[str, Any]) -> str:
    lines = [f"### Video protocol ({report['settings']['preset']} preset)", "",
             "Errors in hand sizes (median keypoint-box diagonal of the hand in the clean clip).", ""]
    for split, summary in report["summaries"].items():
        s = summary
        corr = ", ".join(f"{k} {_fmt(v, '{:.2f}')}" for k, v in s["flexion_correlation"].items())
        lines += [
            f"**{split}** ({', '.join(s['clips'])}):", "",
            "| score | value | target |", "| --- | ---: | --- |",
            f"| covered frames: fit / interpolation | {_fmt(s['covered_fit'])} / {_fmt(s['covered_interp'])} "
            f"(ratio {_fmt(s['covered_ratio'], '{:.2f}')}, {s['covered_frames']} frames, "
            f"{s['covered_missing_frames']} without a fitted hand) | ratio <= 0.85 |",
            f"| covered frames: fit / the fitted tracks' own detections, interpolated | {_fmt(s['covered_fit'])} / "
            f"{_fmt(s['covered_own_interp'])} (ratio {_fmt(s['covered_own_ratio'], '{:.2f}')}) | - |",
            f"| open frames: fit vs confident reference (mean / median) | {_fmt(s['open'])} / {_fmt(s['open_median'])} "
            f"({s['open_frames']} frames; against its own evidence {_fmt(s['open_vs_evidence'])}; worst keypoints "
            f"{_worst_keypoints(s['open_per_keypoint'])}) | <= 0.05 |",
            f"| clips with one track per hand | {s['clips_one_track_per_hand']} of {len(s['clips'])} "
            f"(most tracks on one hand: {s['max_tracks_per_hand']}; tracks on no hand: "
            f"{s['tracks_without_hand']}) | all |",
            f"| frames with two fitted hands on one hand | {s['double_frames']} | 0 |",
            f"| phantom frames (fitted hand where the clean clip shows none) | {s['phantom_frames']} | 0 |",
            f"| fitted tracks whose largest wrist jump exceeds the reference's | {s['hands_jump_above_reference']} of "
            f"{s['fitted_hands']} (largest excess {_fmt(s['max_jump_excess'])}) | 0 |",
            f"| fitted tracks moving faster than the reference allows (its largest move; inside its detection gaps "
            f"{MIN_JERK_PEAK:g}x their average, the peak of a minimum-jerk move) | {s['hands_faster_than_allowed']} of "
            f"{s['fitted_hands']} (largest excess {_fmt(s['max_excess_over_allowed'])}) | - |",
            f"| finger flexion correlation, fit vs detector (mean) | {_fmt(s['flexion_correlation_mean'], '{:.2f}')} "
            f"({corr}) | high |", ""]
    lines += ["Per clip:", "", markdown_table([_clip_row(c) for c in report["clips"]], CLIP_COLUMNS, "clip"), ""]
    return "\n".join(lines)


def run_video_protocol(
    settings: VideoSettings = VideoSettings(), data_root: str | os.PathLike | None = None,
    cache_dir: str | os.PathLike | None = None, out_dir: str | os.PathLike | None = None,
    linker: Linker = _linker, progress: bool = False, config=None,
) -> dict[str, Any]:
    """Run the protocol on ``settings.clips``; returns the report (per clip and pooled over
    the tune and report splits) and, with ``out_dir``, writes video.md and video.json.
    ``config`` (a FitConfig) replaces ``settings.preset``'s (tuning scripts); the report
    records the one that ran. Raises FileNotFoundError when the shared clips are absent."""
    from handmotion.fit import preset
    from handmotion.fit.config import config_to_dict
    from handmotion.prior import load_prior
    from handmotion.runtime import shared_data_root

    paths = clip_paths(shared_data_root(data_root))
    unknown = [c for c in settings.clips if c not in paths]
    if unknown:
        raise ValueError(f"unknown clips {unknown}; choose from {sorted(paths)}")
    missing = [str(paths[c]) for c in settings.clips if not paths[c].is_file()]
    if missing:
        raise FileNotFoundError(f"video protocol clips not found: {missing}; see shared/data/README.md")
    models = protocol_models()
    prior = load_prior("default")
    config = preset(settings.preset) if config is None else config
    clips = []
    for name in settings.clips:
        log.info("video protocol: %s", name)
        clips.append(run_clip(paths[name], config, models, prior, cache_dir, settings.tta_views, linker, progress))
    splits = {"report clips (held out)": [c for c in clips if c["clip"] in REPORT_CLIPS],
              "tuning clips": [c for c in clips if c["clip"] in TUNE_CLIPS]}
    report = {
        "what": "handmotion video protocol (issue 12): painted occluders on real clips, fit vs the clean clip",
        "version": __version__, "settings": dataclasses.asdict(settings), "max_gap_s": MAX_GAP_S,
        "detector": DETECTOR_OPTIONS, "cover_s": COVER_S, "fit_config": config_to_dict(config),
        "summaries": {k: summarize(v) for k, v in splits.items() if v},
        "clips": clips,
    }
    if out_dir is not None:
        write_results(out_dir, "video", render_markdown(report), report)
    return report
