"""The fitted hand's root over a video protocol cover, left to Adam and solved exactly
(``FitConfig.solve_gap_root``; issue 12, docs/benchmarks.md "The root over gaps").

For one clip of the video protocol (default: bird, a tuning clip whose covered hand is
still), every track of the covered hand is fitted three times with the default preset:
the root over frames without evidence left to Adam, solved at the stages' translation
acceleration weight, and solved at the default ``gap_transl_accel``; per frame of the cover
and its margins the script prints the fitted hand's keypoint error against the clean
clip's detection (hand sizes), the same for the track's own detections interpolated over
the cover, and the fitted wrist's depth (m). Needs the protocol's cached detections
(``handmotion benchmark --protocol video`` first, or it detects).

    PYTHONPATH=src python benchmarks/gap_root.py [--clip bird]
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from handmotion.evaluate import video_protocol as vp
from handmotion.evaluate.video_clips import clip_paths
from handmotion.evaluate.video_scores import interpolate_detections, keypoint_error, score_clip
from handmotion.fit import preset
from handmotion.prior import load_prior
from handmotion.runtime import shared_data_root

#: Frames shown either side of the cover.
MARGIN = 3


def main() -> None:
    ap = argparse.ArgumentParser()
    paths = clip_paths(shared_data_root())
    ap.add_argument("--clip", default="bird", choices=sorted(paths))
    ap.add_argument("--cache", default="out/cache/video")
    args = ap.parse_args()
    path = paths[args.clip]
    clip = vp.covered_clip(path, args.cache, vp.TTA_VIEWS)
    if isinstance(clip, str):
        raise SystemExit(f"{args.clip}: {clip}")
    models = vp.protocol_models()
    prior = load_prior("default")
    first, frames = clip.window
    ref = clip.refs[clip.target]
    shown = np.arange(max(first - MARGIN, 0), min(first + frames + MARGIN, clip.frames))
    base = preset("default")
    configs = {"left to Adam": dataclasses.replace(base, solve_gap_root=False),
               "solved, the stages' acceleration weight": dataclasses.replace(base, gap_transl_accel=None),
               f"solved, acceleration weight {base.gap_transl_accel:g} (default)": base}
    runs = []
    for config in configs.values():
        fits, _ = vp.fit_clip(path, clip, config, models, prior)
        scores = score_clip(clip.refs, fits, clip.boxes)
        runs.append([fits[k] for k, p in enumerate(scores["identity"]) if p == clip.target])
    size = ref.size_px
    print(f"{args.clip}: cover frames {first}-{first + frames - 1} ({frames / clip.fps:.2f} s), hand {size:.0f} px; "
          "errors in hand sizes against the clean clip, wrist depth in m\n")
    print("| frame | covered | own detections interpolated | "
          + " | ".join(f"fit, {k}" for k in configs) + " | " + " | ".join(f"wrist depth, {k}" for k in configs) + " |")
    print("| ---: | --- | ---: |" + " ---: |" * (2 * len(configs)))
    for hands in zip(*runs):
        own = interpolate_detections(hands[0].detected, hands[0].detections_px)
        for f in shown:
            if not (ref.present[f] and hands[0].drawn[f]):
                continue
            err = [keypoint_error(h.keypoints2d_px[f], ref.keypoints2d_px[f], size) for h in hands]
            own_err = keypoint_error(own[f], ref.keypoints2d_px[f], size)
            print(f"| {f} | {'yes' if first <= f < first + frames else ''} | {own_err:.3f} | "
                  + " | ".join(f"{e:.3f}" for e in err) + " | " + " | ".join(f"{h.joints3d[f, 0, 2]:.3f}" for h in hands) + " |")


if __name__ == "__main__":
    main()
