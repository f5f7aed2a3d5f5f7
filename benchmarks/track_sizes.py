"""Hand sizes along tracks: how much a tracked hand's size changes between its detections.

    python benchmarks/track_sizes.py [--ratio 2.0] [--window 10] [--video-cache DIR] [--rendered-cache DIR]

Hand size = ``HandDetection.scale_px``, the keypoint-box diagonal (pixels). For the video
protocol's 11 shared clips, clean and occluded (the protocol's cached detections,
``handmotion benchmark --protocol video --cache DIR`` fills them), tracked as the protocol
tracks them (``video_protocol``'s linker), and for the rendered tuning split's tracked
renders (``benchmarks/rendered_tuning.py``'s cache, which holds each render's fitted
track), per track: the detections, the median size, the largest ratio between
consecutive detections (gaps included) and the largest ratio between the sizes within any
``--window`` consecutive detections. Every step above ``--ratio`` is listed with the
sizes of the detections around it. Then, pooled over the clean clips' tracks: the median,
99th percentile and largest consecutive ratio. The data behind "Hand size in linking" in
docs/benchmarks.md (a size gate on linking, tried and not shipped); ``hand_sizes.py``
gives each fitted track's one size, as the fit's 2D weight uses it.
"""

from __future__ import annotations

import argparse
import pickle
from pathlib import Path

import numpy as np

from handmotion.evaluate import video_protocol as vp
from handmotion.evaluate.video_clips import clip_paths
from handmotion.observe.detection import HandDetection
from handmotion.runtime import shared_data_root

CONTEXT = 3  # detections listed on each side of a large step


def describe(label: str, frames: list[int], sizes: np.ndarray, ratio: float, window: int) -> np.ndarray:
    """Print one track's line (and its steps above ``ratio``); returns its (n-1,) consecutive ratios."""
    steps = np.maximum(sizes[1:], sizes[:-1]) / np.minimum(sizes[1:], sizes[:-1])
    spans = [sizes[i:i + window] for i in range(max(len(sizes) - window + 1, 1))]
    in_window = max(s.max() / s.min() for s in spans)
    print(f"{label}: {len(sizes)} detections, median {np.median(sizes):.0f} px, largest step "
          f"{steps.max(initial=1.0):.2f}, largest within {window} detections {in_window:.2f}")
    for i in np.flatnonzero(steps > ratio):
        around = range(max(i - CONTEXT + 1, 0), min(i + CONTEXT + 1, len(sizes)))
        listed = ", ".join(f"{frames[k]}: {sizes[k]:.0f}" for k in around)
        print(f"    step {steps[i]:.2f} from frame {frames[i]} to {frames[i + 1]} (frame: px {listed})")
    return steps


def video_tracks(cache: str, ratio: float, window: int) -> None:
    paths = clip_paths(shared_data_root())
    clean_steps = []
    for name in vp.VideoSettings().clips:
        clean, times = vp.cached_detections(paths[name], None, vp.DETECTOR_OPTIONS, cache, False)
        clip = vp.covered_clip(paths[name], cache, vp.VideoSettings().tta_views)
        for version, frames in (("clean", clean), ("occluded", clip.occluded)):
            for t in vp._linker(frames, times):
                sizes = np.array([d.scale_px for d in t.detections])
                steps = describe(f"{name} {version} track {t.track_id}", list(t.frame_indices), sizes, ratio, window)
                if version == "clean":
                    clean_steps.append(steps)
    pooled = np.concatenate(clean_steps)
    print(f"\nclean clips' tracks, {pooled.size} steps: median {np.median(pooled):.3f}, 99th percentile "
          f"{np.percentile(pooled, 99):.2f}, largest {pooled.max():.2f}\n")


def rendered_tracks(cache: Path, ratio: float, window: int) -> None:
    for path in sorted(cache.glob("*.pkl")):
        obs = pickle.loads(path.read_bytes())["obs"]
        frames = [int(f) for f in np.flatnonzero(obs.present)]
        sizes = np.array([HandDetection(obs.keypoints2d_px[f], obs.side, 1.0).scale_px for f in frames])
        describe(f"rendered {path.stem}", frames, sizes, ratio, window)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ratio", type=float, default=2.0, help="list steps above this size ratio")
    parser.add_argument("--window", type=int, default=10, help="detections per window for the within-window ratio")
    parser.add_argument("--video-cache", default="out/cache/video")
    parser.add_argument("--rendered-cache", type=Path, default=None,
                        help="a benchmarks/rendered_tuning.py cache folder (skipped if not given)")
    args = parser.parse_args()
    video_tracks(args.video_cache, args.ratio, args.window)
    if args.rendered_cache is not None:
        rendered_tracks(args.rendered_cache, args.ratio, args.window)


if __name__ == "__main__":
    main()
