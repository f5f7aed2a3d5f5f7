"""Diagnostic plots as PNG files (matplotlib's Agg canvas: no display, no pyplot state).

* ``plot_confidence``: per track, the keypoint confidence as a heat map (joints x
  video frames), its mean over joints, and the frames where the hand was detected.
* ``plot_jitter``: per track, keypoint acceleration (px / frame^2, mean over joints)
  of the raw detections against the fitted motion's reprojected keypoints, with
  their means in the legend.
* ``plot_loss_curves``: loss terms per optimisation stage, log-y.

Functions take arrays and an output path; files are written atomically.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from handmotion.geometry.checks import check_shape
from handmotion.hand.joints import OPENPOSE_JOINT_NAMES
from handmotion.io import atomic_path

_DPI = 100


@dataclass(frozen=True)
class TrackKeypoints:
    """One track's 2D evidence for the plots: ``confidence (T, 21)`` in [0, 1],
    ``present (T,)`` bool, on video frames ``first_frame .. first_frame + T - 1``;
    optional ``keypoints2d_px (T, 21, 2)`` raw detections and
    ``fitted_keypoints2d_px (T, 21, 2)`` the fitted motion's reprojected keypoints
    (both needed by ``plot_jitter``)."""

    label: str
    confidence: np.ndarray
    present: np.ndarray
    first_frame: int = 0
    keypoints2d_px: np.ndarray | None = None
    fitted_keypoints2d_px: np.ndarray | None = None

    def __post_init__(self) -> None:
        check_shape(np.asarray(self.confidence), ("T", 21), f"{self.label}: confidence")
        T = np.asarray(self.confidence).shape[0]
        check_shape(np.asarray(self.present), (T,), f"{self.label}: present")
        for name in ("keypoints2d_px", "fitted_keypoints2d_px"):
            if getattr(self, name) is not None:
                check_shape(np.asarray(getattr(self, name)), (T, 21, 2), f"{self.label}: {name}")

    @property
    def frames(self) -> np.ndarray:
        return self.first_frame + np.arange(len(self.present))


def _save(fig: Figure, out_path: str | os.PathLike) -> None:
    FigureCanvasAgg(fig)
    with atomic_path(out_path, suffix=".png") as tmp:
        fig.savefig(tmp, format="png", dpi=_DPI)


def _check_tracks(tracks: Sequence[TrackKeypoints]) -> None:
    if not tracks:
        raise ValueError("no tracks to plot: pass at least one TrackKeypoints")


def plot_confidence(out_path: str | os.PathLike, tracks: Sequence[TrackKeypoints]) -> None:
    """Per track: heat map of confidence (21 joints x frames), mean confidence over
    joints and the detected frames, on a shared video-frame axis."""
    _check_tracks(tracks)
    fig = Figure(figsize=(10, 1.0 + 3.2 * len(tracks)), layout="constrained")
    axes = fig.subplots(2 * len(tracks), 1, sharex=True, gridspec_kw={"height_ratios": [3, 1.2] * len(tracks)},
                        squeeze=False)[:, 0]
    for k, track in enumerate(tracks):
        conf = np.asarray(track.confidence, dtype=np.float64)
        present = np.asarray(track.present, dtype=bool)
        frames = track.frames
        heat, line = axes[2 * k], axes[2 * k + 1]
        image = heat.imshow(conf.T, aspect="auto", origin="upper", cmap="viridis", vmin=0.0, vmax=1.0,
                            extent=(frames[0] - 0.5, frames[-1] + 0.5, 20.5, -0.5), interpolation="nearest")
        heat.set_yticks(range(0, 21, 4), [OPENPOSE_JOINT_NAMES[j] for j in range(0, 21, 4)], fontsize=7)
        heat.set_title(f"{track.label}: keypoint confidence ({present.mean():.0%} of {len(present)} frames detected)",
                       fontsize=9)
        fig.colorbar(image, ax=heat, fraction=0.02, pad=0.01, label="confidence")
        line.fill_between(frames, 0, 1, where=present, step="mid", color="0.85", label="detected", linewidth=0)
        line.plot(frames, conf.mean(1), color="C0", linewidth=1, label="mean over joints")
        line.set_ylim(0, 1.05)
        line.set_ylabel("conf.")
        line.legend(loc="lower right", fontsize=7, ncols=2)
    axes[-1].set_xlabel("video frame")
    _save(fig, out_path)


def keypoint_acceleration_px(keypoints2d_px: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Per-frame keypoint acceleration: (T, 21, 2) pixels, (T,) bool -> (T,) px / frame^2,
    the mean over joints of ``|x[t+1] - 2 x[t] + x[t-1]|``; NaN where frames t-1..t+1
    are not all valid (and at both ends)."""
    x = np.asarray(keypoints2d_px, dtype=np.float64)
    check_shape(x, ("T", None, 2), "keypoints2d_px")
    valid = np.asarray(valid, dtype=bool)
    check_shape(valid, (x.shape[0],), "valid")
    acc = np.full(len(x), np.nan)
    if len(x) >= 3:
        second = np.linalg.norm(x[2:] - 2 * x[1:-1] + x[:-2], axis=-1).mean(-1)
        ok = valid[2:] & valid[1:-1] & valid[:-2]
        acc[1:-1] = np.where(ok, second, np.nan)
    return acc


def plot_jitter(out_path: str | os.PathLike, tracks: Sequence[TrackKeypoints]) -> None:
    """Per track: acceleration of the raw detections (frames detected three in a row)
    and of the fitted reprojected keypoints (every frame), px / frame^2, log-y."""
    _check_tracks(tracks)
    missing = [t.label for t in tracks if t.keypoints2d_px is None or t.fitted_keypoints2d_px is None]
    if missing:
        raise ValueError(f"plot_jitter needs keypoints2d_px and fitted_keypoints2d_px for every track; "
                         f"missing for {missing}")
    fig = Figure(figsize=(10, 0.8 + 2.6 * len(tracks)), layout="constrained")
    axes = fig.subplots(len(tracks), 1, sharex=True, squeeze=False)[:, 0]
    for ax, track in zip(axes, tracks):
        raw = keypoint_acceleration_px(track.keypoints2d_px, track.present)
        fit = keypoint_acceleration_px(track.fitted_keypoints2d_px, np.ones(len(track.present), dtype=bool))
        for values, name, color in ((raw, "detections", "C3"), (fit, "fitted motion", "C0")):
            mean = np.nanmean(values) if np.isfinite(values).any() else math.nan
            ax.plot(track.frames, np.maximum(values, 1e-3), color=color, linewidth=1,
                    label=f"{name} (mean {mean:.2f} px/frame²)")
        ax.set_yscale("log")
        ax.set_ylabel("px / frame²")
        ax.set_title(f"{track.label}: keypoint acceleration (mean over joints)", fontsize=9)
        ax.legend(loc="upper right", fontsize=8)
        ax.grid(True, which="major", alpha=0.3)
    axes[-1].set_xlabel("video frame")
    _save(fig, out_path)


def plot_loss_curves(out_path: str | os.PathLike, history: Mapping[str, Sequence[Mapping[str, float]]]) -> None:
    """Loss curves: ``history`` maps stage name -> per-iteration dicts of term -> value
    (e.g. ``FitResult.history``); one panel per stage, one line per term, log-y
    (non-positive values are left out)."""
    stages = [(name, list(steps)) for name, steps in history.items() if len(steps)]
    if not stages:
        raise ValueError("no loss history to plot: every stage is empty")
    fig = Figure(figsize=(5 * len(stages), 3.6), layout="constrained")
    axes = fig.subplots(1, len(stages), squeeze=False)[0]
    for ax, (name, steps) in zip(axes, stages):
        terms = list(dict.fromkeys(k for step in steps for k in step))
        for i, term in enumerate(terms):
            values = np.array([step.get(term, np.nan) for step in steps], dtype=np.float64)
            values[~(values > 0)] = np.nan
            if np.isfinite(values).any():
                ax.plot(np.arange(len(values)), values, color=f"C{i % 10}", linewidth=2 if term == "total" else 1,
                        label=term)
        ax.set_yscale("log")
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("iteration")
        ax.grid(True, which="major", alpha=0.3)
        ax.legend(fontsize=7)
    axes[0].set_ylabel("loss")
    _save(fig, out_path)
