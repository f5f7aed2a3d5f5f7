"""Protocol 3, "rendered": held-out real motions rendered into videos, then detected and
fitted by the whole product, scored in 3D against the motion that was rendered.

Per recording of ``LEAP_VALIDATION_RECORDINGS`` (real Leap motion the shipped prior never
saw, shared/data/real_motion/leap):

1. the recorded joints are fitted by the built-in hand (``trajectory_to_motion``, IK): the
   rendered hand's motion, so its joints are the ground truth (the model's own joints:
   this protocol tests detection, tracking and the fit, not the keypoint definitions,
   which the real-motion protocol covers);
2. the motion is placed in front of a camera and rendered as the demo renders
   (``demo.render_demo_video``: openhand mesh over a textured background, an occluder
   sliding over the hand for part of the clip);
3. ``pipeline.run`` processes the video as a user's video (MediaPipe detection, tracking,
   landmarks -> IK initialisation, the multi-stage fit with the shipped prior, at the
   default settings), into a temporary folder;
4. per frame of the fitted track, the fit and the per-frame estimate (the fit's
   initialisation: IK on the detector's landmarks, SLERP over frames without one) are
   scored against the ground truth, over every frame and over the frames the occluder
   covers (the hand's centre behind it); and per finger, the flexion's correlation with the
   rendered motion's over the detected frames (the video protocol scores it against the
   detector, which has no 3D truth).

Rows: ``per-frame (detected frames)`` (no answer elsewhere), ``per-frame + SLERP`` and
``fitted`` over all frames, and the same three over the occluded frames. Metrics pooled
over recordings (evaluate/rows.py). Target (issue 12): fitted PA-MPJPE at most 0.8x the
per-frame estimate's, overall and on the occluded frames.
"""

from __future__ import annotations

import dataclasses
import logging
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from handmotion import __version__
from handmotion.constants import EVAL_SEED_BASE, PRIOR_FPS
from handmotion.demo import IMAGE_SIZE, render_demo_video
from handmotion.evaluate.protocols import crop_trajectory
from handmotion.evaluate.metrics import finite_or_none
from handmotion.evaluate.rows import pooled_joint_metrics
from handmotion.evaluate.simulate import SimConfig, place_in_camera
from handmotion.evaluate.tables import JOINT_COLUMNS, Column, markdown_table, write_results
from handmotion.evaluate.video_scores import flexion, flexion_correlation
from handmotion.hand import load_hand_model, mirror_hand_model
from handmotion.hand.joints import FINGERS
from handmotion.motion.datasets.trajectories import LEAP_VALIDATION_RECORDINGS, load_joint_trajectory, trajectory_to_motion
from handmotion.pipeline import run
from handmotion.runtime import SHARED_DATA_ENV, shared_data_root

log = logging.getLogger(__name__)

#: Target of issue 12: fitted PA-MPJPE at most this fraction of the per-frame estimate's.
TARGET_RATIO = 0.8
#: Rows of the flexion table: (label, estimate).
FLEXION_ROWS: tuple[tuple[str, str], ...] = (("per-frame (IK on the detector's landmarks)", "init"), ("fitted (HMP)", "fit"))
#: Row order of the tables: (row, estimate, frames).
ROWS: tuple[tuple[str, str, str], ...] = (
    ("per-frame (detected frames)", "init", "detected"),
    ("per-frame + SLERP", "init", "all"),
    ("fitted (HMP)", "fit", "all"),
    ("per-frame, occluded (detected frames)", "init", "occluded-detected"),
    ("per-frame + SLERP, occluded", "init", "occluded"),
    ("fitted (HMP), occluded", "fit", "occluded"),
)


@dataclass(frozen=True)
class RenderedSettings:
    """Sizes of one run: the recordings (None: every validation recording), each cropped
    to ``max_seconds``; the product's options for ``pipeline.run`` (``fast``, ``tta``)."""

    recordings: tuple[str, ...] | None = None
    max_seconds: float = 4.0
    fast: bool = False
    tta: bool = True


#: The test suite's variant: one 2 s recording, no test-time augmentation, the fast preset.
QUICK = RenderedSettings(recordings=("pinch__right_31",), max_seconds=2.0, fast=True, tta=False)
FULL = RenderedSettings()


def recording_motion(name: str, folder: Path, model, max_seconds: float = FULL.max_seconds):
    """The built-in hand's motion of Leap recording ``name`` in ``folder`` as this protocol
    renders it, before it is placed in front of the camera: the first ``max_seconds``
    seconds of the recorded joints fitted by ``model`` (IK, ``trajectory_to_motion``;
    betas (10,) fitted to the recording's hand)."""
    return trajectory_to_motion(crop_trajectory(load_joint_trajectory(folder / f"{name}.npz"), max_seconds), model)


def _render(name: str, folder: Path, model, seed: int, settings: RenderedSettings, video: Path):
    """Render recording ``name``; returns (ground-truth joints (T, 21, 3) camera frame,
    occluded (T,) bool, K (3, 3))."""
    truth = place_in_camera(recording_motion(name, folder, model, settings.max_seconds), model,
                            np.random.default_rng(seed), SimConfig(image_size=IMAGE_SIZE, distance_m=(0.35, 0.45)))
    K = np.asarray(truth.meta["K"])
    with torch.no_grad():
        vertices = truth.vertices(model).numpy()
        joints = truth.joints(model).double()
    occluded = render_demo_video(vertices, model.faces.numpy(), K, video, seed)
    return joints, torch.from_numpy(occluded), K


def _frame_masks(present: torch.Tensor, occluded: torch.Tensor) -> dict[str, torch.Tensor]:
    return {"all": torch.ones_like(present), "detected": present, "occluded": occluded,
            "occluded-detected": occluded & present}


def fitted_joints(fitted, model) -> dict[str, torch.Tensor]:
    """(T, 21, 3) joints (metres, camera frame, float64) of a FitResult's fit ("fit") and
    of its initialisation ("init"), posed by the side's model: a right hand the detector
    called left is fitted as a left hand and scored as such (an honest miss). ``model``
    is the right-hand model."""
    right = fitted.motion.side == "right"
    side_model = model if right else mirror_hand_model(model)
    with torch.no_grad():
        return {"fit": fitted.motion.joints(side_model).double(),
                "init": (fitted.init.motion if right else fitted.init.motion.mirrored()).joints(side_model).double()}


def evaluate_recording(name: str, folder: Path, model, seed: int, settings: RenderedSettings,
                       progress: bool = False) -> dict[str, Any]:
    """Render, run the product and collect one recording's joints and masks (module
    docstring). Returns the fitted track's Observations, the per-frame predictions
    ((T, 21, 3) metres, "fit" and "init"), ground truth (T, 21, 3), masks (T,) and info."""
    with tempfile.TemporaryDirectory() as tmp:
        video = Path(tmp) / f"{name}.mp4"
        gt, occluded, K = _render(name, folder, model, seed, settings, video)
        t0 = time.perf_counter()
        result = run(video, Path(tmp) / "out", progress=progress, intrinsics=K, max_hands=1, fast=settings.fast,
                     tta=settings.tta, seed=seed)
        seconds = time.perf_counter() - t0
    obs, fitted = max(result.fits, key=lambda pair: pair[0].num_frames)
    first = int(obs.meta.get("first_frame", 0))
    frames = slice(first, first + obs.num_frames)
    pred = fitted_joints(fitted, model)
    masks = _frame_masks(fitted.init.present.clone(), occluded[frames])
    return {"name": name, "observations": obs, "pred": pred, "gt": gt[frames], "masks": masks,
            "info": {"recording": name, "seed": seed, "frames": int(obs.num_frames), "first_frame": first,
                     "video_frames": int(gt.shape[0]), "tracks": len(result.fits), "fitted_side": obs.side,
                     "detected_fraction": float(obs.detected_fraction), "occluded_frames": int(occluded[frames].sum()),
                     "pipeline_seconds": seconds}}


def _targets(rows: dict[str, dict[str, float | None]]) -> list[dict[str, Any]]:
    out = []
    for scope, fit_row, ref_row in (("all frames", "fitted (HMP)", "per-frame (detected frames)"),
                                    ("occluded frames", "fitted (HMP), occluded", "per-frame, occluded (detected frames)"),
                                    ("occluded frames vs SLERP", "fitted (HMP), occluded", "per-frame + SLERP, occluded")):
        value, ref = rows[fit_row].get("PA-MPJPE"), rows[ref_row].get("PA-MPJPE")
        threshold = None if ref is None else TARGET_RATIO * ref
        out.append({"target": f"fitted PA-MPJPE <= {TARGET_RATIO} x {ref_row} ({scope})", "value": value,
                    "threshold": threshold, "reached": None if value is None or threshold is None else value <= threshold})
    return out


def flexion_r(preds: list[torch.Tensor], gts: list[torch.Tensor], masks: list[torch.Tensor]) -> dict[str, float | None]:
    """Per finger, the Pearson r between the flexion of (T_i, 21, 3) predicted and true
    joints (``video_scores.flexion``, the video protocol's definition) over the frames of
    the (T_i,) bool ``masks``, pooled over sequences (a mirror image bends its fingers
    alike, so a hand fitted as left counts too); None where either is constant."""
    return flexion_correlation(np.concatenate([flexion(p.numpy()[m.numpy()]) for p, m in zip(preds, masks)]),
                               np.concatenate([flexion(g.numpy()[m.numpy()]) for g, m in zip(gts, masks)]))


def run_rendered(settings: RenderedSettings = FULL, out_dir: str | Path | None = None, seed: int = 0,
                 data_root: str | Path | None = None, progress: bool = True) -> dict[str, Any]:
    """Run protocol 3 and (with ``out_dir``) write ``rendered.md`` and ``rendered.json``.
    FileNotFoundError naming the folder where the recordings are absent."""
    folder = shared_data_root(data_root) / "real_motion" / "leap"
    names = settings.recordings or LEAP_VALIDATION_RECORDINGS
    missing = [n for n in names if not (folder / f"{n}.npz").is_file()]
    if missing:
        raise FileNotFoundError(f"real-motion recordings {missing} not found in {folder} (set {SHARED_DATA_ENV})")
    t_start = time.perf_counter()
    model = load_hand_model("openhand", side="right")
    recs = [evaluate_recording(n, folder, model, EVAL_SEED_BASE + 1000 * seed + 700 + k, settings, progress)
            for k, n in enumerate(names)]
    for r in recs:  # per recording: where the pooled numbers come from
        for key, estimate, frames in (("per_frame_pa_mpjpe", "init", "detected"), ("fitted_pa_mpjpe", "fit", "all")):
            r["info"][key] = finite_or_none(pooled_joint_metrics([r["pred"][estimate]], [r["gt"]],
                                                                  [r["masks"][frames]]))["PA-MPJPE"]
    rows = {}
    for label, estimate, frames in ROWS:
        rows[label] = finite_or_none(pooled_joint_metrics([r["pred"][estimate] for r in recs], [r["gt"] for r in recs],
                                                          [r["masks"][frames] for r in recs]))
        rows[label]["frames"] = int(sum(int(r["masks"][frames].sum()) for r in recs))
    report = {
        "what": "handmotion benchmark --protocol rendered (issue 12, protocol 3)", "version": __version__,
        "seed": seed, "settings": dataclasses.asdict(settings), "fps": PRIOR_FPS,
        "recordings": [r["info"] for r in recs], "rows": rows, "targets": _targets(rows),
        "flexion_r": {label: flexion_r([r["pred"][estimate] for r in recs], [r["gt"] for r in recs],
                                       [r["masks"]["detected"] for r in recs]) for label, estimate in FLEXION_ROWS},
        "seconds": time.perf_counter() - t_start,
    }
    if out_dir is not None:
        write_results(out_dir, "rendered", render_markdown(report), report)
    return report


def render_markdown(report: dict[str, Any]) -> str:
    """The protocol's markdown page from its JSON-ready report."""
    s = report["settings"]
    recs = report["recordings"]
    lines = ["# Rendered real motion (protocol 3)", "",
             f"{len(recs)} held-out Leap recordings (<= {s['max_seconds']:g} s each, {sum(r['frames'] for r in recs)} "
             f"track frames, {sum(r['occluded_frames'] for r in recs)} occluded), rendered with the demo's renderer and "
             f"occluder, processed by `pipeline.run` (fast={s['fast']}, tta={s['tta']}); ground truth: the rendered "
             f"motion's joints. handmotion {report['version']}, seed {report['seed']}, {report['seconds']:.0f} s.", "",
             markdown_table([{"label": k, **v} for k, v in report["rows"].items()],
                            JOINT_COLUMNS + (Column("frames", "frames", "{:d}"),), label_header="estimate, frames"), "",
             "| target | fitted | threshold | reached |", "| --- | ---: | ---: | --- |"]
    fmt = lambda v: "-" if v is None else f"{v:.2f}"  # noqa: E731
    for t in report["targets"]:
        lines.append(f"| {t['target']} | {fmt(t['value'])} | {fmt(t['threshold'])} | "
                     f"{ {True: 'yes', False: '**no**', None: 'n/a'}[t['reached']] } |")
    lines += ["", "Finger flexion against the rendered motion's, Pearson r over the detected frames (sum of the "
              "angles between consecutive bones, as the video protocol scores it against the detector):", "",
              markdown_table([{"label": label, **corr} for label, corr in report["flexion_r"].items()],
                             [Column(f, f) for f in FINGERS], label_header="estimate")]
    lines += ["", "| recording | track frames | detected | occluded frames | tracks | fitted side (truth: right) | "
              "per-frame PA-MPJPE (detected) | fitted PA-MPJPE | pipeline s |",
              "| --- | ---: | ---: | ---: | ---: | --- | ---: | ---: | ---: |"]
    for r in recs:
        lines.append(f"| {r['recording']} | {r['frames']} | {100 * r['detected_fraction']:.0f}% | {r['occluded_frames']} | "
                     f"{r['tracks']} | {r['fitted_side']} | {fmt(r.get('per_frame_pa_mpjpe'))} | "
                     f"{fmt(r.get('fitted_pa_mpjpe'))} | {r['pipeline_seconds']:.0f} |")
    return "\n".join(lines) + "\n"
