"""Time the overlay video alone: ``render.write_overlay_video`` on the shared real video.

    python benchmarks/overlay_speed.py [--repeats 5] [--video PATH]

The stage `handmotion fit` ends with (decode every frame again, rasterise, shade and
composite the fitted mesh, encode), without the detection and the fit before it, so that
repeated runs are cheap and a before/after comparison (``PYTHONPATH=<checkout>/src``) can
alternate the two versions. The mesh is a generated motion of the built-in hand (seed 0)
placed in front of the video's camera (``evaluate.simulate.place_in_camera``, default
intrinsics of the frame size), one hand on every frame. Prints, per repeat and as the
median, the wall time and this process's CPU time (all its threads) in seconds and as a
ratio to the video's duration.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from handmotion import render
from handmotion.evaluate.simulate import SimConfig, place_in_camera
from handmotion.hand import load_hand_model
from handmotion.motion.synth import generate_motion
from handmotion.observe.video import probe_video

sys.path.insert(0, str(Path(__file__).resolve().parent))
from detect_speed import default_video  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--video", type=Path, default=None, help="default: the shared human_hand_video.mp4")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    video = args.video or default_video()
    info = probe_video(video)
    model = load_hand_model("openhand", side="right")
    motion = place_in_camera(generate_motion(info.n_frames, seed=0), model, np.random.default_rng(0),
                             SimConfig(image_size=(info.width, info.height), distance_m=(0.4, 0.4)))
    K = np.asarray(motion.meta["K"])
    print(f"{video.name}: {info.n_frames} frames, {info.width}x{info.height}, {info.duration:.1f} s; "
          f"{args.repeats} repeats\n")
    print("| repeat | wall s | wall / video duration | CPU s | CPU / video duration |\n|---|---|---|---|---|")
    walls, cpus = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.repeats):
            c0, t0 = time.process_time(), time.perf_counter()
            render.write_overlay_video(video, [(motion, model)], K, Path(tmp) / "overlay.mp4", progress=False)
            walls.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
            print(f"| {k + 1} | {walls[-1]:.1f} | {walls[-1] / info.duration:.2f}x | {cpus[-1]:.1f} | "
                  f"{cpus[-1] / info.duration:.2f}x |", flush=True)
    wall, cpu = statistics.median(walls), statistics.median(cpus)
    print(f"| median | {wall:.1f} | {wall / info.duration:.2f}x | {cpu:.1f} | {cpu / info.duration:.2f}x |")


if __name__ == "__main__":
    main()
