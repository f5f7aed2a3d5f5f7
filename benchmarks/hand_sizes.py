"""Hand sizes in pixels on the three tuning splits and their report splits (issue 12,
docs/benchmarks.md "The 2D weight by hand size"): per track, ``Evidence.hand_size_px``
(the median keypoint-box diagonal), which ``FitConfig.kp2d_reference_px`` scales by.

- video: every fitted-length track of the protocol's occluded clips (cached detections,
  ``--cache``; run ``handmotion benchmark --protocol video`` first);
- rendered tuning: the cached tracks of ``rendered_tuning.py`` (its default cache);
- real motion: every shared Leap recording as the real-motion protocol observes it (4 s).

    PYTHONPATH=src python benchmarks/hand_sizes.py
"""

from __future__ import annotations

import argparse
import pickle
import sys
from pathlib import Path

import numpy as np

from handmotion.evaluate import real_motion as rm
from handmotion.evaluate import video_protocol as vp
from handmotion.evaluate.video_clips import clip_paths
from handmotion.fit.evidence import Evidence
from handmotion.motion.datasets.trajectories import LEAP_VALIDATION_RECORDINGS
from handmotion.runtime import shared_data_root

sys.path.insert(0, str(Path(__file__).resolve().parent))
from rendered_tuning import DEFAULT_CACHE  # noqa: E402


def video_sizes(name: str, cache: str) -> list[float]:
    """Hand sizes (px) of the occluded clip's tracks of at least ``MIN_FIT_FRAMES`` frames."""
    path = clip_paths(shared_data_root())[name]
    clip = vp.covered_clip(path, cache, vp.TTA_VIEWS)
    _, observations = vp.observe_tracks(path, clip.tracks(), clip.times)
    return [Evidence.from_observations(o).hand_size_px for o in observations if o.num_frames >= vp.MIN_FIT_FRAMES]


def row(label: str, sizes: list[float]) -> str:
    s = np.asarray(sizes)
    return f"| {label} | {len(s)} | {s.min():.0f} | {np.median(s):.0f} | {s.max():.0f} |"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cache", default="out/cache/video", help="the video protocol's detection cache")
    args = ap.parse_args()
    print("| split | tracks | min px | median px | max px |\n| --- | ---: | ---: | ---: | ---: |")
    for label, clips in (("video tuning clips", vp.TUNE_CLIPS), ("video report clips", vp.REPORT_CLIPS)):
        print(row(label, [s for c in clips for s in video_sizes(c, args.cache)]), flush=True)
    print(row("video: human_hand_video", video_sizes("human_hand_video", args.cache)))
    recs = [pickle.loads(p.read_bytes()) for p in sorted(DEFAULT_CACHE.glob("*.pkl"))]
    print(row("rendered tuning split", [Evidence.from_observations(r["obs"]).hand_size_px for r in recs]))
    folder = shared_data_root() / "real_motion" / "leap"
    names = sorted(p.stem for p in folder.glob("*.npz"))
    for label, keep in (("real-motion training split", False), ("real-motion report split", True)):
        seqs = rm.real_sequences(folder, [n for n in names if (n in LEAP_VALIDATION_RECORDINGS) == keep], max_seconds=4.0)
        print(row(label, [Evidence.from_observations(s.observations).hand_size_px for s in seqs]), flush=True)


if __name__ == "__main__":
    main()
