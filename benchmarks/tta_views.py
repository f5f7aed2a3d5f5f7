"""Front end accuracy of the fast path: the landmark-only tracker against MediaPipe's own
video mode, and what confidence each number of crop TTA views buys against the paper's
whole-frame TTA (11 views, gamma 4 px).

Usage: python benchmarks/tta_views.py [--every 5] [--asl-every 6]

Table 1, per video: detection rate of MediaPipe video mode (``solutions.hands``) and of
``HandTracker``, and the mean pixel distance between their keypoints on frames where
both found the hand (nearest hand), per keypoint and overall; CPU ms per frame of each.

Table 2, on every ``--every``-th frame of the shared video and every ``--asl-every``-th
frame of the ASL clips, for the tracker's detections: the reference confidence is the
paper's TTA (11 whole-frame views through static-mode MediaPipe, gamma 4 px); each row
is crop TTA (``tta.crop_tta_sigma``) with the first N of 11 views, with the full or the
lite landmark network: Pearson r and mean |difference| against the reference, r
against crop TTA with 11 views of the same network (how much of the 11-view signal N
views keep), mean confidence, CPU ms per frame for the views.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from detect_speed import default_video  # noqa: E402

from handmotion.hand.joints import OPENPOSE_JOINT_NAMES  # noqa: E402
from handmotion.observe.hand_tracker import DEFAULT_SEARCH_INTERVAL, HandTracker  # noqa: E402
from handmotion.observe.landmark_model import LandmarkModel  # noqa: E402
from handmotion.observe.mediapipe_detector import MediaPipeHandDetector  # noqa: E402
from handmotion.observe.tracking import keypoint_distance, suppress_duplicates  # noqa: E402
from handmotion.observe.tta import (DEFAULT_GAMMA_PX, PAPER_VIEWS, confidence_from_sigma,  # noqa: E402
                                    crop_view_keypoints, tta_keypoint_sigma)
from handmotion.observe.video import iter_frames  # noqa: E402

#: A MediaPipe hand and a tracker hand are the same hand within this many hand sizes.
MATCH_GATE = 0.5
VIEW_COUNTS = (2, 3, 4, 6, 8, 11)


def compare_trackers(video: Path, search_interval: int = DEFAULT_SEARCH_INTERVAL) -> dict:
    """Detection counts and keypoint distance of HandTracker vs MediaPipe video mode; a
    MediaPipe hand is matched to the nearest tracker hand within MATCH_GATE hand sizes."""
    dists, n, found_mp, found_tr = [], 0, 0, 0
    cpu_mp = cpu_tr = 0.0
    with MediaPipeHandDetector(static_image_mode=False, max_num_hands=2) as mp, \
            HandTracker(max_num_hands=2, search_interval=search_interval) as tracker:
        for frame in iter_frames(video):
            n += 1
            c0 = time.process_time()
            a, _ = suppress_duplicates(mp(frame.image_rgb))
            c1 = time.process_time()
            b, _ = suppress_duplicates(tracker(frame.image_rgb))
            cpu_mp, cpu_tr = cpu_mp + c1 - c0, cpu_tr + time.process_time() - c1
            found_mp += len(a)
            found_tr += len(b)
            for det in a:
                d = [np.linalg.norm(det.keypoints2d_px - o.keypoints2d_px, axis=1) for o in b
                     if keypoint_distance(det, o) < MATCH_GATE]
                if d:
                    dists.append(min(d, key=np.mean))
    dists = np.array(dists)
    return {"frames": n, "hands_mp": found_mp, "hands_tr": found_tr, "matched": len(dists),
            "mean_px": float(dists.mean()), "median_px": float(np.median(dists.mean(axis=1))),
            "per_joint": dists.mean(axis=0), "cpu_mp": 1000 * cpu_mp / n, "cpu_tr": 1000 * cpu_tr / n,
            "searches": tracker.n_searches}


def collect_confidences(video: Path, every: int, seed: int = 0) -> dict:
    """Reference and crop-view confidences (hand-frames, 21) on every ``every``-th frame."""
    out: dict = {"ref": [], "ref_cpu": 0.0}
    lite = LandmarkModel(0)
    for net in ("full", "lite"):
        out[net] = []
        out[f"{net}_cpu"] = 0.0
    with HandTracker(max_num_hands=2) as tracker, \
            MediaPipeHandDetector(static_image_mode=True, max_num_hands=2) as static:
        nets = {"full": tracker.landmarks, "lite": lite}
        for frame in iter_frames(video):
            detections, _ = suppress_duplicates(tracker(frame.image_rgb))
            if frame.index % every or not detections:
                continue
            c0 = time.process_time()
            ref = tta_keypoint_sigma(frame.image_rgb, detections, static, np.random.default_rng([seed, frame.index]),
                                     PAPER_VIEWS)
            out["ref_cpu"] += time.process_time() - c0
            keep = [i for i, (sigma, _) in enumerate(ref) if sigma is not None]
            out["ref"] += [confidence_from_sigma(ref[i][0], DEFAULT_GAMMA_PX) for i in keep]
            for name, net in nets.items():
                rng = np.random.default_rng([seed, frame.index])
                c0 = time.process_time()  # all 11 views, to take the first N of them
                views = crop_view_keypoints(frame.image_rgb, [detections[i] for i in keep], net, rng, PAPER_VIEWS)
                out[f"{name}_cpu"] += (time.process_time() - c0) / PAPER_VIEWS  # per view
                out[name] += list(views)
    out["frames"] = len(out["ref"])
    return out


def _sigma(views: np.ndarray) -> np.ndarray:
    return np.sqrt(views.var(axis=0).mean(axis=-1))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--video", type=Path, default=default_video())
    parser.add_argument("--every", type=int, default=5)
    parser.add_argument("--asl-every", type=int, default=6)
    args = parser.parse_args()
    if not args.video.is_file():
        raise SystemExit(f"video not found: {args.video}; set HANDMOTION_SHARED_DATA or pass --video")
    logging.basicConfig(level=logging.WARNING)
    cv2.setNumThreads(1)
    asl = sorted((args.video.parent / "asl").glob("*.mkv"))
    print(f"load: {os.getloadavg()[0]:.1f} (1-min average, 2 CPUs shared)\n")

    print("| video | frames | hands: MediaPipe video mode | hands: landmark-only tracker | palm-detector frames (tracker) "
          "| mean keypoint distance (px) | median per frame (px) | CPU ms/frame MediaPipe | CPU ms/frame tracker |")
    print("|---|---|---|---|---|---|---|---|---|")
    per_joint = None
    for video in [args.video, *asl]:
        r = compare_trackers(video)
        per_joint = r["per_joint"] if video == args.video else per_joint
        print(f"| {video.name} | {r['frames']} | {r['hands_mp']} | {r['hands_tr']} | {r['searches']} | {r['mean_px']:.2f} "
              f"| {r['median_px']:.2f} | {r['cpu_mp']:.1f} | {r['cpu_tr']:.1f} |")
    print(f"\nper keypoint, {args.video.name} (px): "
          + ", ".join(f"{name} {d:.2f}" for name, d in zip(OPENPOSE_JOINT_NAMES, per_joint)))

    for label, videos, every in ((args.video.name, [args.video], args.every), ("ASL clips (10)", asl, args.asl_every)):
        parts = [collect_confidences(v, every) for v in videos]
        ref = np.concatenate([np.stack(p["ref"]) for p in parts if p["ref"]])
        n_frames = sum(p["frames"] for p in parts)
        ref_cpu = 1000 * sum(p["ref_cpu"] for p in parts) / n_frames
        print(f"\n{label}: {n_frames} hand-frames; reference = whole-frame TTA, {PAPER_VIEWS} views "
              f"(mean confidence {ref.mean():.3f}, {ref_cpu:.0f} CPU ms per hand-frame)\n")
        print("| network | views | r vs reference | mean abs diff vs reference | r vs same network, 11 views "
              "| mean confidence | CPU ms per hand-frame (views) |")
        print("|---|---|---|---|---|---|---|")
        for net in ("full", "lite"):
            views = np.concatenate([np.stack(p[net]) for p in parts if p[net]])  # (N, 11, 21, 2)
            per_view_ms = 1000 * sum(p[f"{net}_cpu"] for p in parts) / n_frames
            conf11 = confidence_from_sigma(_sigma(np.moveaxis(views, 1, 0)), DEFAULT_GAMMA_PX)
            for n in VIEW_COUNTS:
                conf = confidence_from_sigma(_sigma(np.moveaxis(views[:, :n], 1, 0)), DEFAULT_GAMMA_PX)
                r_ref = np.corrcoef(conf.ravel(), ref.ravel())[0, 1]
                r_11 = np.corrcoef(conf.ravel(), conf11.ravel())[0, 1]
                print(f"| {net} | {n} | {r_ref:.3f} | {np.abs(conf - ref).mean():.3f} | {r_11:.3f} | {conf.mean():.3f} "
                      f"| {n * per_view_ms:.0f} |")
    print(f"\nload at the end: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
