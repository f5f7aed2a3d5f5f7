"""Fit settings on the rendered protocol's tuning split (issue 12): the training-split Leap
recordings (those the shipped prior was trained on; ``LEAP_VALIDATION_RECORDINGS`` are the
report split and are refused) rendered and detected exactly as ``handmotion benchmark
--protocol rendered`` does, then refitted with stage-2 variants of the ``default`` preset.

The detections do not depend on the fit settings, so each recording is rendered and run
through ``pipeline.run`` once; the fitted track's Observations, ground truth and occluder
mask are kept in ``--cache`` (a pickle per recording; the default folder is named after
the tracker, ``hand_tracker.TRACKER_ID``, whose detections it holds) and every variant
refits them. The pickles hold tracked Observations, so a change of the linking
(``observe/tracking.py``) needs an empty ``--cache`` folder too: the folder's name does
not change with it.
Printed per variant, PA-MPJPE (mm) against the rendered motion's joints: the fit over all
frames and over the occluded frames, on the tracks fitted as right hands (the rendered
hand's side) and on all tracks, and the RA-MPJPE (wrist-rooted, so the hand's orientation
counts) of the right tracks' occluded frames; the per-frame estimate (detected frames) for reference;
the finger flexion's Pearson r against the rendered motion's (detected frames, all tracks;
the video protocol's definition, ``video_scores.flexion``), the thumb's and the five
fingers' mean, of the fit and of the per-frame estimate.
Recording k is rendered with seed ``EVAL_SEED_BASE + 800 + k`` (the report split uses
``+ 700 + k``).

    PYTHONPATH=src python benchmarks/rendered_tuning.py                  # all variants
    PYTHONPATH=src python benchmarks/rendered_tuning.py --variants default "3D weight"
"""

from __future__ import annotations

import argparse
import dataclasses
import pickle
import sys
import time
from pathlib import Path

import numpy as np
import torch

from handmotion.constants import EVAL_SEED_BASE
from handmotion.evaluate.rows import pooled_joint_metrics
from handmotion.fit import fit, preset
from handmotion.hand import load_hand_model
from handmotion.motion.datasets.trajectories import leap_training_recordings
from handmotion.observe.hand_tracker import TRACKER_ID
from handmotion.prior import load_prior
from handmotion.rendered import FULL, evaluate_recording, fitted_joints, flexion_r
from handmotion.runtime import shared_data_root

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fit_variants import handedness_variants, pick, replace_stage, residual_variants, shared_variants  # noqa: E402

#: Where the detections are cached by default: one folder per tracker (its detections differ).
DEFAULT_CACHE = Path("out/cache/rendered_tuning") / TRACKER_ID
#: Seed offset of the tuning renders (the report split's is 700).
SEED_OFFSET = 800


def variants() -> dict[str, object]:
    base = preset("default")
    out = {"default (3D weight 1e5, 3D scale 10 mm, 2D weight 0.05, pose residual 10 / 3, handedness ramp 0.5 -> 0.9)": base}
    for w in (0.0, 1e4, 3e4, 5e4, 1e5, 2e5, 1e6):
        out[f"3D weight {w:g}"] = replace_stage(base, "stage2", landmarks3d=w)
    out["3D scale 30 mm"] = dataclasses.replace(base, gm_sigma_m=0.03)
    for w in (0.02, 0.1, 0.2, 0.5):
        out[f"2D weight {w:g}"] = replace_stage(base, "stage2", kp2d=w)
    out["3D weight 1e5, 2D weight 0.2"] = replace_stage(base, "stage2", landmarks3d=1e5, kp2d=0.2)
    out.update(residual_variants(base))
    out.update(handedness_variants(base))
    out.update(shared_variants(base))
    return out


def detect_split(folder: Path, names: list[str], cache: Path, model) -> list[dict]:
    """Render + ``pipeline.run`` each recording once (``rendered.evaluate_recording``,
    cached): the longest fitted track's Observations, ground truth and occluded mask."""
    cache.mkdir(parents=True, exist_ok=True)
    out = []
    for k, name in enumerate(names):
        path = cache / f"{name}.pkl"
        if not path.is_file():
            rec = evaluate_recording(name, folder, model, EVAL_SEED_BASE + SEED_OFFSET + k, FULL)
            tmp_path = path.with_suffix(".tmp")
            tmp_path.write_bytes(pickle.dumps({"name": name, "obs": rec["observations"], "gt": rec["gt"],
                                               "occluded": rec["masks"]["occluded"]}))
            tmp_path.replace(path)
        out.append(pickle.loads(path.read_bytes()))
        vote = out[-1]["obs"].meta["side_decision"]
        print(f"{name}: {out[-1]['obs'].num_frames} frames, fitted as {out[-1]['obs'].side} (label vote "
              f"{vote['label_vote']:+.2f}, chirality vote {vote['geometry_vote'] or 0.0:+.2f})", flush=True)
    return out


def collect(recs: list[dict], results, model) -> tuple[list, ...]:
    """Per recording of ``recs`` and its FitResult in ``results``: the fitted and the
    per-frame joints (T, 21, 3), the truth, the detected and the occluded frames (T,)
    and whether the track was fitted as a right hand."""
    preds, inits, gts, detected, occluded, right = [], [], [], [], [], []
    for r, res in zip(recs, results):
        joints = fitted_joints(res, model)
        preds.append(joints["fit"])
        inits.append(joints["init"])
        gts.append(r["gt"])
        detected.append(res.init.present.clone())
        occluded.append(r["occluded"])
        right.append(res.motion.side == "right")
    return preds, inits, gts, detected, occluded, right


def score(recs: list[dict], config, model, prior) -> dict[str, float]:
    results = (fit(r["obs"], prior=prior, config=config, model=model) for r in recs)
    preds, inits, gts, detected, occluded, right = collect(recs, results, model)

    def pooled(pred, masks, keep) -> dict[str, float]:  # evaluate_motion's metrics over the kept tracks
        idx = [i for i in range(len(recs)) if keep[i]]
        return pooled_joint_metrics([pred[i] for i in idx], [gts[i] for i in idx], [masks[i] for i in idx])

    def pa(pred, masks, keep) -> float:
        return pooled(pred, masks, keep)["PA-MPJPE"]

    def flexion_summary(pred, masks):  # (thumb r, five fingers' mean r); all tracks (a mirror image bends alike)
        corr = flexion_r(pred, gts, masks)
        return corr["thumb"], float(np.mean([v for v in corr.values() if v is not None]))

    every = [torch.ones_like(m) for m in detected]
    r_only, all_ = right, [True] * len(recs)
    occluded_right = pooled(preds, occluded, r_only)
    return {"fit right": pa(preds, every, r_only), "occluded right": occluded_right["PA-MPJPE"],
            "occluded right RA": occluded_right["RA-MPJPE"],
            "per-frame right": pa(inits, detected, r_only), "fit all": pa(preds, every, all_),
            "occluded all": pa(preds, occluded, all_), "per-frame all": pa(inits, detected, all_),
            "flexion fit": flexion_summary(preds, detected), "flexion per-frame": flexion_summary(inits, detected)}


def load_split() -> tuple[argparse.Namespace, Path, object, object, list[dict]]:
    """The command line (``--cache``, ``--variants``), the Leap folder, the right-hand
    model, the shipped prior and the tuning split's cached detections (``detect_split``)."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--cache", type=Path, default=DEFAULT_CACHE)
    ap.add_argument("--variants", nargs="*", default=None, help="run only the variants whose name contains one of these")
    args = ap.parse_args()
    folder = shared_data_root() / "real_motion" / "leap"
    model = load_hand_model("openhand", side="right")
    recs = detect_split(folder, leap_training_recordings(folder), args.cache, model)
    return args, folder, model, load_prior("default"), recs


def main() -> None:
    args, folder, model, prior, recs = load_split()
    n_right = sum(r["obs"].side == "right" for r in recs)
    print(f"\ntuning split: {len(recs)} recordings, {n_right} fitted as right hands (the rendered side)\n")
    print("| variant | fit, right tracks | occluded, right | occluded, right: RA-MPJPE | per-frame, right | fit, all tracks | "
          "occluded, all | per-frame, all | flexion r, fit: thumb / mean | per-frame: thumb / mean | s |\n"
          "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for name, config in pick(variants(), args.variants).items():
        t0 = time.perf_counter()
        m = score(recs, config, model, prior)
        print(f"| {name} | {m['fit right']:.2f} | {m['occluded right']:.2f} | {m['occluded right RA']:.2f} | "
              f"{m['per-frame right']:.2f} | "
              f"{m['fit all']:.2f} | {m['occluded all']:.2f} | {m['per-frame all']:.2f} | "
              f"{m['flexion fit'][0]:.2f} / {m['flexion fit'][1]:.2f} | "
              f"{m['flexion per-frame'][0]:.2f} / {m['flexion per-frame'][1]:.2f} | {time.perf_counter() - t0:.0f} |",
              flush=True)


if __name__ == "__main__":
    main()
