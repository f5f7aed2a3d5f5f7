"""Fit settings on the video protocol's tuning clips (issue 12): ``handmotion benchmark
--protocol video`` (the same clips, occluders, detections and scores) with variants of the
``default`` preset's translation terms. Tuning clips only (``TUNE_CLIPS``) unless
``--report`` is given, which scores the held-out clips as well (for the report after the
choice, never to choose).

Detections come from the protocol's cache (``--cache``, the CLI's default), so after the
first run each variant costs only the fits.

    PYTHONPATH=src python benchmarks/video_tuning.py
    PYTHONPATH=src python benchmarks/video_tuning.py --variants "acceleration 1" --report
    PYTHONPATH=src python benchmarks/video_tuning.py --variants "shipped default" --per-clip
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from handmotion.evaluate.video_protocol import REPORT_CLIPS, TUNE_CLIPS, VideoSettings, run_video_protocol
from handmotion.fit import preset

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fit_variants import handedness_variants, pick, replace_schedule, replace_stage, residual_variants, shared_variants  # noqa: E402


def variants() -> dict[str, object]:
    base = preset("default")
    out = {"translation acceleration 0 (velocity term only, the paper's)": replace_stage(base, None, transl_accel=0.0)}
    for w in (0.3, 1.0, 3.0, 10.0):  # the shipped 0.1 is the base
        out[f"translation acceleration {w:g}"] = replace_stage(base, None, transl_accel=w)
    out["acceleration 0, velocity weight 500 (100x)"] = replace_stage(base, None, transl_accel=0.0, transl_smooth=500.0)
    out["learning rate 0.7x every 200 iterations (the authors'; constant within 100 + 150)"] = replace_schedule(
        base, lr_step=200, lr_gamma=0.7)
    out["learning rate 0.7x every 200, acceleration 0 (main before issue 12's video work)"] = replace_schedule(
        replace_stage(base, None, transl_accel=0.0), lr_step=200, lr_gamma=0.7)
    out["learning rate halved every 25 iterations"] = replace_schedule(base, lr_step=25, lr_gamma=0.5)
    out["shipped default (preset('default'), docs/fitting.md)"] = base
    for w in (0.0, 0.02, 0.1, 0.2, 0.5):  # 0: what the 2D term does to the fingers (the thumb's flexion)
        out[f"2D weight {w:g} in stage 2"] = replace_stage(base, "stage2", kp2d=w)
    for w in (5e4, 2e5):
        out[f"3D weight {w:g} in stage 2"] = replace_stage(base, "stage2", landmarks3d=w)
    out.update(residual_variants(base))
    out.update(handedness_variants(base))
    out.update(shared_variants(base))
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cache", default="out/cache/video")
    ap.add_argument("--variants", nargs="*", default=None, help="run only the variants whose name contains one of these")
    ap.add_argument("--report", action="store_true", help="also score the held-out clips")
    ap.add_argument("--per-clip", action="store_true",
                    help="after each variant's rows, its covered-frame error per clip: fit / interpolation")
    args = ap.parse_args()
    clips = TUNE_CLIPS + (REPORT_CLIPS if args.report else ())
    print("| variant | clips | covered: fit / interp. (ratio) | open: mean / median | jumps above ref. (largest excess) | "
          "faster than allowed | phantom | double | flexion r (thumb) | s |\n| --- | --- | --- | --- | --- | --- | ---: | ---: | ---: | ---: |")
    for name, config in pick(variants(), args.variants).items():
        t0 = time.perf_counter()
        report = run_video_protocol(VideoSettings(clips=clips), cache_dir=args.cache, config=config)
        for split, s in report["summaries"].items():
            print(f"| {name} | {split.split(' ')[0]} | {s['covered_fit']:.3f} / {s['covered_interp']:.3f} "
                  f"({s['covered_ratio']:.2f}) | {s['open']:.3f} / {s['open_median']:.3f} | "
                  f"{s['hands_jump_above_reference']} of {s['fitted_hands']} ({s['max_jump_excess']:.3f}) | "
                  f"{s['hands_faster_than_allowed']} of {s['fitted_hands']} | "
                  f"{s['phantom_frames']} | {s['double_frames']} | {s['flexion_correlation_mean']:.2f} "
                  f"(thumb {_r(s['flexion_correlation']['thumb'])}) | "
                  f"{time.perf_counter() - t0:.0f} |", flush=True)
        if args.per_clip:
            print(f"|  | per clip, covered: {'; '.join(_covered(c) for c in report['clips'])} |" + " |" * 8, flush=True)


def _r(value: float | None) -> str:
    """A correlation to two decimals, '-' where there is none."""
    return "-" if value is None else f"{value:.2f}"


def _covered(clip: dict) -> str:
    """'name fit / interpolation' of one clip's covered frames (hand sizes; mean over them)."""
    if "skipped" in clip or not clip["covered_fit"]:
        return f"{clip['clip']} -"
    return f"{clip['clip']} {np.mean(clip['covered_fit']):.2f} / {np.mean(clip['covered_interp']):.2f}"


if __name__ == "__main__":
    main()
