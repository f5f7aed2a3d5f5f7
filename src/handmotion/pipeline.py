"""The whole product in one call: video (or Observations) -> results folder.

``run(video, out_dir, **options)`` detects and tracks every hand, initialises and
fits each track with the motion prior, and writes (atomically: a failure leaves no
half-written folder)::

    OUT/summary.json               what was run, on what, with which settings; key numbers
    OUT/tracks/<id>/motion.npz     the HandMotion (hm.HandMotion.load) + joints_cam (T,21,3)
                                   [+ vertices_cam (T,V,3) with save_vertices]
    OUT/tracks/<id>/observations.npz  the evidence it was fitted to
    OUT/tracks/<id>/motion.bvh     the track's skeleton animation (BVH, ``bvh_units``)
    OUT/overlay.mp4                the input with each fitted mesh drawn over it
    OUT/plots/*.png                confidence / detections, jitter, loss curves
    OUT/hand.glb                   animated skinned glTF of every track
    OUT/report.html                the results page (video, 3D hand, plots, summary), built from the files above

Each step stays callable on its own: ``hm.detect``, ``hm.fit``, ``handmotion.render``.
"""

from __future__ import annotations

import dataclasses
import logging
import platform
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
from tqdm.auto import tqdm

from handmotion import __version__
from handmotion.constants import MAX_GAP_S, TTA_VIEWS
from handmotion.fit import FitResult, fit, preset
from handmotion.fit.config import config_to_dict
from handmotion.geometry.camera import project_points
from handmotion.hand import load_hand_model, mirror_hand_model
from handmotion.io import atomic_dir, write_json
from handmotion.observe.observations import Observations
from handmotion.observe.tracking import MIN_FIT_FRAMES
from handmotion.runtime import check_device

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RunOptions:
    """Every setting of ``run`` (written into summary.json)."""

    hand_model: str = "openhand"  # "openhand" or a MANO_RIGHT.pkl / .npz path
    prior: str | None = None  # checkpoint path; None: the shipped default
    intrinsics: Any = None  # None, {"fx","fy","cx","cy"}, K, or a JSON path
    max_hands: int = 2
    tta: bool = True
    tta_views: int = TTA_VIEWS  # crop views (docs/speed.md); the paper's: 11
    max_gap_s: float = MAX_GAP_S  # a track survives detection gaps this long; the prior fills them
    model_complexity: int | None = None  # MediaPipe model: 0 lite, 1 full; None: lite with ``fast``, else full
    mirrored_input: bool = False
    fps: float | None = None  # frame rate of an image folder
    fast: bool = False  # the "fast" fitting preset and (unless model_complexity is given) the lite detector
    device: str = "cpu"
    save_vertices: bool = False
    bvh_units: str = "m"  # length unit of motion.bvh: "m" or "cm"
    side_by_side: bool = False
    overwrite: bool = False
    seed: int = 0

    @property
    def detector_complexity(self) -> int:
        """The MediaPipe model that runs: ``model_complexity``, else 0 (lite) with ``fast``, else 1."""
        if self.model_complexity is not None:
            return self.model_complexity
        return 0 if self.fast else 1

    def __post_init__(self) -> None:
        if isinstance(self.intrinsics, (np.ndarray, torch.Tensor)):  # keep the settings JSON-ready
            object.__setattr__(self, "intrinsics", np.asarray(self.intrinsics, dtype=np.float64).tolist())
        check_device(self.device)
        from handmotion.render.bvh import BVH_UNITS

        if self.bvh_units not in BVH_UNITS:
            raise ValueError(f"bvh_units must be one of {sorted(BVH_UNITS)}, got {self.bvh_units!r}")


@dataclass(frozen=True)
class RunModels:
    """What ``run`` loads before it reads the input: the hand model of each side
    (``hands["right"]``, ``hands["left"]``) and the motion prior, for the options in
    ``key`` (hand_model, prior). Load once with ``load_run_models`` and pass to many
    ``run`` calls with those options: ``handmotion batch`` does, once per worker."""

    key: tuple[str, str | None]
    hands: dict[str, Any]
    prior: Any


def models_key(options: RunOptions) -> tuple[str, str | None]:
    """The options that decide which models ``load_run_models`` loads."""
    return (options.hand_model, options.prior)


def load_run_models(options: RunOptions) -> RunModels:
    """Load the hand models and the prior of ``options`` (on the CPU; ``run`` moves them
    to ``options.device``). Raises FileNotFoundError / ValueError on a bad hand model or
    checkpoint."""
    from handmotion.prior import load_prior

    right = load_hand_model(options.hand_model, side="right")
    return RunModels(key=models_key(options), hands={"right": right, "left": mirror_hand_model(right)},
                     prior=load_prior(options.prior or "default"))


def _observations(video: Path, options: RunOptions, progress: bool) -> tuple[list[Observations], dict[str, Any], float]:
    """Tracks from a video / image folder (detection) or from a saved Observations file."""
    t0 = time.perf_counter()
    if video.suffix == ".npz":
        tracks = [Observations.load(video)]
        info = {"kind": "observations", "path": str(video)}
    else:
        from handmotion.observe.detect import detect

        tracks = detect(video, max_hands=options.max_hands, tta=options.tta, tta_views=options.tta_views,
                        model_complexity=options.detector_complexity,
                        intrinsics=options.intrinsics, mirrored_input=options.mirrored_input, fps=options.fps,
                        seed=options.seed, max_gap_s=options.max_gap_s, progress=progress)
        probe = tracks[0].meta["video"]  # detect records the VideoInfo it read
        info = {"kind": "video", "path": str(video), "width": probe["width"], "height": probe["height"],
                "fps": probe["fps"], "frames": probe["n_frames"], "frames_read": tracks[0].meta["n_video_frames"]}
    return tracks, info, time.perf_counter() - t0


def _fit_tracks(tracks: list[Observations], models, prior, options: RunOptions, progress: bool):
    config = preset("fast" if options.fast else "default", seed=options.seed)
    fitted: list[tuple[Observations, FitResult]] = []
    skipped: list[dict[str, Any]] = []
    for obs in tracks:
        if obs.num_frames < MIN_FIT_FRAMES:
            skipped.append({"track": obs.track_id, "frames": obs.num_frames,
                            "reason": f"shorter than {MIN_FIT_FRAMES} frames"})
            log.warning("track %d: %d frames, too short to fit; skipped", obs.track_id, obs.num_frames)
            continue
        try:
            fitted.append((obs, fit(obs, prior=prior, config=config, model=models["right"], progress=progress)))
        except ValueError as exc:  # e.g. no frame with an initial estimate
            skipped.append({"track": obs.track_id, "frames": obs.num_frames, "reason": str(exc)})
            log.warning("track %d skipped: %s", obs.track_id, exc)
    return fitted, skipped, config


def _track_summary(obs: Observations, res: FitResult) -> dict[str, Any]:
    return {
        "track": obs.track_id, "side": obs.side, "frames": obs.num_frames,
        "first_frame": int(obs.meta.get("first_frame", 0)),
        "detected_fraction": obs.detected_fraction, "init_source": res.init.source,
        "hand_size_px": res.motion.meta["hand_size_px"], "kp2d_weight_scale": res.motion.meta["kp2d_weight_scale"],
        "weak_frames_interpolated": res.motion.meta["weak_frames_interpolated"],
        "stages": {s.name: {"seconds": round(s.seconds, 3), "iterations": len(s.history) - 1,
                            "restarts": s.restarts, "final_loss_terms": s.final} for s in res.stages},
    }


def _write_results(tmp: Path, video: Path, fitted, models, options: RunOptions, progress: bool) -> dict[str, float]:
    """Write every output file into ``tmp``; returns seconds per step. Fitting is over,
    so the models move to the CPU, where the fitted motions and the renderer live."""
    from handmotion import render

    models = {side: model.to("cpu") for side, model in models.items()}
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    plot_tracks, overlay_tracks, glb_tracks = [], [], []
    (tmp / "plots").mkdir()
    bar = tqdm(total=len(fitted) + 1, desc="write results", unit="step", disable=not progress, leave=False)
    for obs, res in fitted:
        folder = tmp / "tracks" / str(obs.track_id)
        folder.mkdir(parents=True)
        model = models[res.motion.side]
        motion = res.motion.to(torch.float32)
        with torch.no_grad():
            joints = motion.joints(model)
            extra = {"joints_cam": joints.numpy()}
            if options.save_vertices:
                extra["vertices_cam"] = motion.vertices(model).numpy()
        res.motion.save(folder / "motion.npz", extra=extra)
        obs.save(folder / "observations.npz")
        render.export_bvh(folder / "motion.bvh", motion, model, units=options.bvh_units)
        fitted_kp = project_points(joints.double(), torch.tensor(obs.K)).numpy()
        label = f"track {obs.track_id} ({obs.side})"
        plot_tracks.append(render.TrackKeypoints(label, obs.confidence, obs.present, int(obs.meta.get("first_frame", 0)),
                                                 obs.keypoints2d_px, fitted_kp))
        overlay_tracks.append(render.OverlayTrack(motion, model))
        glb_tracks.append((motion, model, f"track_{obs.track_id}_{obs.side}"))
        if res.stages:
            render.plot_loss_curves(tmp / "plots" / f"loss_track{obs.track_id}.png", res.history)
        bar.update()
    render.plot_confidence(tmp / "plots" / "confidence.png", plot_tracks)
    render.plot_jitter(tmp / "plots" / "jitter.png", plot_tracks)
    render.export_glb(tmp / "hand.glb", glb_tracks)
    bar.update()
    bar.close()
    timings["write_files"] = time.perf_counter() - t0
    if video.suffix != ".npz":
        t0 = time.perf_counter()
        render.write_overlay_video(video, overlay_tracks, fitted[0][0].K, tmp / "overlay.mp4",
                                   side_by_side=options.side_by_side, observations=[o for o, _ in fitted],
                                   fps=options.fps, progress=progress)
        timings["overlay"] = time.perf_counter() - t0
    return timings


@dataclass
class RunResult:
    """What ``run`` produced: the summary (as written to summary.json) and, per fitted
    track, its observations and FitResult."""

    summary: dict[str, Any]
    fits: list[tuple[Observations, FitResult]]


def run(
    video: str | Path,
    out_dir: str | Path,
    progress: bool = True,
    finalize: Callable[[Path, "RunResult"], None] | None = None,
    models: RunModels | None = None,
    **options: Any,
) -> RunResult:
    """Detect, fit and write every hand track of ``video`` into ``out_dir``.

    Args:
        video: a video file, a folder of images (give ``fps``), or an Observations .npz.
        out_dir: results folder; an existing non-empty one is refused unless
            ``overwrite=True``.
        progress: progress bars.
        finalize: called with the (temporary) results folder and the result before the
            folder is put in place, to add files to it (the demo adds its evaluation).
        models: the hand models and prior from ``load_run_models`` with the same
            hand_model and prior (None: loaded here).
        **options: fields of ``RunOptions``.
    """
    opts = RunOptions(**options)
    video = Path(video)
    if not video.exists():
        raise FileNotFoundError(f"input not found: {video}")
    torch.manual_seed(opts.seed)
    loaded = load_run_models(opts) if models is None else models  # fails early on a bad model or checkpoint
    if loaded.key != models_key(opts):
        raise ValueError(f"run: models loaded for (hand_model, prior) {loaded.key}, options ask for {models_key(opts)}")
    models = {side: model.to(opts.device) for side, model in loaded.hands.items()}
    prior = loaded.prior.to(opts.device)
    with atomic_dir(out_dir, overwrite=opts.overwrite) as tmp:
        tracks, input_info, t_detect = _observations(video, opts, progress)
        t0 = time.perf_counter()
        fitted, skipped, config = _fit_tracks(tracks, models, prior, opts, progress)
        t_fit = time.perf_counter() - t0
        if not fitted:
            raise ValueError(f"no hand track of {video} could be fitted: {skipped}")
        timings = {"detect": t_detect, "fit": t_fit, **_write_results(tmp, video, fitted, models, opts, progress)}
        summary = {
            "what": "handmotion fit: hand motion recovered with the HMP method (motion prior + multi-stage fitting)",
            "input": input_info,
            "settings": dataclasses.asdict(opts),
            "fit_config": config_to_dict(config),
            "seed": opts.seed,
            "versions": {"handmotion": __version__, "torch": torch.__version__, "python": platform.python_version(),
                         "hand_model": models["right"].name, "prior": getattr(prior, "source", opts.prior or "default")},
            "intrinsics": {"K": np.asarray(fitted[0][0].K).tolist(),
                           "source": fitted[0][0].meta.get("intrinsics_source", "observations file")},
            "tracks": [_track_summary(o, r) for o, r in fitted],
            "skipped_tracks": skipped,
            "timings_s": {k: round(v, 3) for k, v in timings.items()},
        }
        result = RunResult(summary=summary, fits=fitted)
        if finalize is not None:
            finalize(tmp, result)
        write_json(tmp / "summary.json", result.summary)
        from handmotion.render import write_report

        write_report(tmp)
    return result


def format_summary(summary: dict[str, Any], out_dir: str | Path) -> str:
    """A one-screen text summary of a ``run``."""
    inp = summary["input"]
    lines = [f"input: {inp['path']}" + (f" ({inp['width']}x{inp['height']}, {inp['fps']:.3g} fps, {inp['frames']} frames)"
                                        if inp["kind"] == "video" else "")]
    for t in summary["tracks"]:
        stages = ", ".join(f"{k} {v['seconds']:.1f} s" for k, v in t["stages"].items())
        weak = t["weak_frames_interpolated"]
        lines.append(f"track {t['track']}: {t['side']} hand, {t['frames']} frames, "
                     f"{100 * t['detected_fraction']:.0f}% detected"
                     + (f" ({weak} of them weak, their pose interpolated)" if weak else "")
                     + f", init from {t['init_source']}; {stages}")
    for s in summary["skipped_tracks"]:
        lines.append(f"track {s['track']} skipped: {s['reason']}")
    lines.append("time: " + ", ".join(f"{k} {v:.1f} s" for k, v in summary["timings_s"].items()))
    return "\n".join(lines + closing_lines(out_dir))


#: What a person opens first in a results folder, best first, with what it shows.
OPEN_FIRST = (("report.html", "video, 3D hand and plots on one timeline"),
              ("overlay.mp4", "the fitted hands drawn over the video"),
              ("hand.glb", "the animated 3D hands"))


def closing_lines(out_dir: str | Path) -> list[str]:
    """The last lines of a run: where the results are and what to open first."""
    out = Path(out_dir).resolve()
    lines = [f"results: {out}"]
    first = next(((name, what) for name, what in OPEN_FIRST if (out / name).is_file()), None)
    if first is not None:
        view = f"; or `handmotion view {out}`" if first[0] == "report.html" else ""
        lines.append(f"open first: {out / first[0]} ({first[1]}{view}); numbers: summary.json")
    lines.append("per track: tracks/<id>/motion.npz (hm.HandMotion.load) and motion.bvh; every track: hand.glb")
    return lines
