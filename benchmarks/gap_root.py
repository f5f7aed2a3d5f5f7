"""The fitted hand's root over a video protocol cover, left to Adam and solved exactly
(``FitConfig.solve_gap_root``; issue 12, docs/benchmarks.md "The root over gaps").

For one clip of the video protocol (default: bird, a tuning clip whose covered hand is
still), every track of the covered hand is fitted twice with the default preset, once with
the root over frames without evidence left to Adam and once solved; per frame of the cover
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
from handmotion.evaluate.video_clips import VIDEO_CLIPS, clip_name
from handmotion.evaluate.video_scores import interpolate_detections, keypoint_error, score_clip
from handmotion.fit import preset
from handmotion.hand import load_hand_model, mirror_hand_model
from handmotion.prior import load_prior
from handmotion.runtime import shared_data_root

#: Frames shown either side of the cover.
MARGIN = 3


def main() -> None:
    ap = argparse.ArgumentParser()
    paths = {clip_name(p): shared_data_root() / p for p in VIDEO_CLIPS}
    ap.add_argument("--clip", default="bird", choices=sorted(paths))
    ap.add_argument("--cache", default="out/cache/video")
    args = ap.parse_args()
    path = paths[args.clip]
    clip = vp.covered_clip(path, args.cache, vp.TTA_VIEWS)
    if isinstance(clip, str):
        raise SystemExit(f"{args.clip}: {clip}")
    right = load_hand_model("openhand", side="right")
    models = {"right": right, "left": mirror_hand_model(right)}  # as the protocol
    prior = load_prior("default")
    first, frames = clip.window
    ref = clip.refs[clip.target]
    shown = np.arange(max(first - MARGIN, 0), min(first + frames + MARGIN, clip.frames))
    runs = {}
    for label, solved in (("left to Adam", False), ("solved", True)):
        config = dataclasses.replace(preset("default"), solve_gap_root=solved)
        fits, _ = vp.fit_clip(path, clip, config, models, prior)
        scores = score_clip(clip.refs, fits, clip.boxes)
        runs[label] = [fits[k] for k, p in enumerate(scores["identity"]) if p == clip.target]
    size = ref.size_px
    print(f"{args.clip}: cover frames {first}-{first + frames - 1} ({frames / clip.fps:.2f} s), hand {size:.0f} px; "
          "errors in hand sizes against the clean clip, wrist depth in m\n")
    print("| frame | covered | own detections interpolated | fit, left to Adam | fit, solved | wrist depth, left to Adam | wrist depth, solved |")
    print("| ---: | --- | ---: | ---: | ---: | ---: | ---: |")
    adam, solved = runs["left to Adam"], runs["solved"]
    for a, b in zip(adam, solved):
        own = interpolate_detections(a.detected, a.detections_px)
        for f in shown:
            if not (ref.present[f] and a.drawn[f]):
                continue
            err = [keypoint_error(x[f], ref.keypoints2d_px[f], size) for x in (own, a.keypoints2d_px, b.keypoints2d_px)]
            print(f"| {f} | {'yes' if first <= f < first + frames else ''} | {err[0]:.3f} | {err[1]:.3f} | {err[2]:.3f} | "
                  f"{a.joints3d[f, 0, 2]:.3f} | {b.joints3d[f, 0, 2]:.3f} |")


if __name__ == "__main__":
    main()
