"""How many hands the tracker finds per frame on the shared real clips (clean, no occluder).

For each clip of ``../shared/data/videos`` (the ten ASL clips and human_hand_video.mp4), the
tracker that ``handmotion detect`` runs (``hand_tracker.HandTracker``, the video protocol's
detector settings ``video_protocol.DETECTOR_OPTIONS``) is run over every frame; printed per
clip: the frames with 0, 1 and 2 hands, the frames on which the palm detector ran, and, where
the tracker has them, the frames on which it ran again with the tracked hands painted out and
the hands that found. With ``PYTHONPATH`` pointing at another checkout's ``src`` the same
command counts that version's tracker (the before/after table in docs/video_frontend.md).

    PYTHONPATH=src python benchmarks/hands_per_frame.py [CLIP ...]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from handmotion.evaluate.video_clips import clip_paths
from handmotion.evaluate.video_protocol import DETECTOR_OPTIONS
from handmotion.observe.hand_tracker import HandTracker
from handmotion.observe.video import iter_frames
from handmotion.runtime import shared_data_root


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("clips", nargs="*", help="clip names (default: every shared clip)")
    args = ap.parse_args()
    paths = clip_paths(shared_data_root())
    names = args.clips or sorted(paths)
    print("| clip | frames | 0 hands | 1 hand | 2 hands | palm-detector frames | again, tracked hands painted out | "
          "hands found so | s |\n| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    totals = np.zeros(3, dtype=int)
    for name in names:
        t0 = time.perf_counter()
        counts = np.zeros(3, dtype=int)
        with HandTracker(**DETECTOR_OPTIONS) as tracker:
            for frame in iter_frames(paths[name]):
                counts[len(tracker(frame.image_rgb))] += 1
            beside = getattr(tracker, "n_beside_searches", "-")
            found = getattr(tracker, "n_found_beside", "-")
            searches = tracker.n_searches
        totals += counts
        print(f"| {name} | {counts.sum()} | {counts[0]} | {counts[1]} | {counts[2]} | {searches} | {beside} | {found} | "
              f"{time.perf_counter() - t0:.1f} |", flush=True)
    print(f"| all | {totals.sum()} | {totals[0]} | {totals[1]} | {totals[2]} | | | | |")


if __name__ == "__main__":
    main()
