"""How the 3D landmarks' errors are built, for the two detectors the tuning splits use
(issue 12): MediaPipe on the rendered tuning split (its tracks fitted as right hands;
detections from ``rendered_tuning.py``'s cache, made there if missing) and the real-motion
protocol's simulated detector (``DetectorSim``, seed 0) on the real-motion training split
(first 4 s of each recording). Both against the known joints, in the camera's axes;
joint 0 is left out of every number (Leap's palm centre has no wrist, and the rendered hand
has no forearm, so MediaPipe's wrist sits at the cut).

Printed per detector, pooled over the detected frames (mm):

- centroid-aligned: the mean joint error after removing each frame's centroid (what the
  fit's 3D term measures); its part across the camera ray and along it (depth);
- similarity-aligned: after a per-frame Procrustes alignment with scale (PA-MPJPE);
- the same after averaging the centroid-aligned landmarks over the detected frames within
  +-2, +-7 and +-15 frames: how much of the error a temporal filter could remove;
- the correlation of the centroid-aligned error with itself 1, 8 and 15 frames later.

    PYTHONPATH=src python benchmarks/landmark_errors.py
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch

from handmotion.evaluate import real_motion as rm
from handmotion.geometry import align
from handmotion.hand import load_hand_model
from handmotion.motion.datasets.trajectories import leap_training_recordings
from handmotion.runtime import shared_data_root

sys.path.insert(0, str(Path(__file__).resolve().parent))
from rendered_tuning import DEFAULT_CACHE, detect_split  # noqa: E402

#: Half-widths (frames) of the temporal averages tried.
HALF_WINDOWS = (2, 7, 15)
#: Lags (frames) of the error's autocorrelation.
LAGS = (1, 8, 15)
#: Joints scored (joint 0 left out, module docstring).
JOINTS = slice(1, 21)


def aligned_error(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """(F,) mean joint distance of ``pred`` (F, J, 3) moved onto ``gt`` (F, J, 3) by each
    frame's best similarity (geometry/align.py), in the inputs' units."""
    moved = align.similarity_align(torch.from_numpy(pred), torch.from_numpy(gt)).numpy()
    return np.linalg.norm(moved - gt, axis=-1).mean(-1)


def error_structure(tracks: list[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> dict[str, float]:
    """``tracks``: (landmarks (T, 21, 3), ground truth (T, 21, 3), detected (T,) bool), metres,
    camera axes. Returns the module docstring's numbers in mm (correlations unitless)."""
    out: dict[str, list[np.ndarray]] = {k: [] for k in ("centroid", "across", "along", "similarity")}
    out.update({f"avg {h}": [] for h in HALF_WINDOWS})
    pairs: dict[int, list[np.ndarray]] = {k: [] for k in LAGS}
    for lm, gt, det in tracks:
        lm, gt = lm[:, JOINTS].astype(np.float64), gt[:, JOINTS].astype(np.float64)
        lc, gc = lm - lm.mean(1, keepdims=True), gt - gt.mean(1, keepdims=True)
        frames = np.flatnonzero(det)
        e = lc[frames] - gc[frames]  # (F, J, 3)
        ray = gt[frames].mean(1, keepdims=True)
        ray = ray / np.linalg.norm(ray, axis=-1, keepdims=True)  # (F, 1, 3)
        depth = (e * ray).sum(-1)  # (F, J)
        out["centroid"].append(np.linalg.norm(e, axis=-1).mean(-1))
        out["along"].append(np.abs(depth).mean(-1))
        out["across"].append(np.linalg.norm(e - depth[..., None] * ray, axis=-1).mean(-1))
        out["similarity"].append(aligned_error(lm[frames], gt[frames]))
        for h in HALF_WINDOWS:
            near = np.abs(frames[:, None] - frames[None, :]) <= h  # (F, F) detected frames within h
            avg = (near[..., None, None] * lc[frames][None]).sum(1) / near.sum(1)[:, None, None]
            out[f"avg {h}"].append(aligned_error(avg, gt[frames]))
        err = np.full(lm.shape, np.nan)
        err[frames] = e
        for k in LAGS:
            a, b = err[:-k].reshape(-1), err[k:].reshape(-1)
            keep = ~np.isnan(a) & ~np.isnan(b)
            pairs[k].append(np.stack([a[keep], b[keep]]))
    res = {k: 1000.0 * float(np.concatenate(v).mean()) for k, v in out.items()}
    for k in LAGS:
        ab = np.concatenate(pairs[k], axis=1)
        res[f"lag {k}"] = float(np.corrcoef(ab[0], ab[1])[0, 1])
    return res


def track(obs, gt) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``error_structure``'s input for one track: its Observations' landmarks (T, 21, 3),
    the ground truth ``gt`` (T, 21, 3) and the detected frames (T,)."""
    return np.asarray(obs.landmarks3d), np.asarray(gt), np.asarray(obs.confidence).max(-1) > 0


def main() -> None:
    folder = shared_data_root() / "real_motion" / "leap"
    names = leap_training_recordings(folder)
    model = load_hand_model("openhand", side="right")
    recs = [r for r in detect_split(folder, names, DEFAULT_CACHE, model) if r["obs"].side == "right"]
    mediapipe = [track(r["obs"], r["gt"]) for r in recs]
    seqs = rm.real_sequences(folder, names, sim=rm.DetectorSim(), max_seconds=4.0)
    simulated = [track(s.observations, s.gt_joints) for s in seqs]
    rows = {f"MediaPipe, rendered tuning split ({len(recs)} tracks fitted as right hands)": error_structure(mediapipe),
            f"DetectorSim, real-motion training split ({len(seqs)} recordings, first 4 s)": error_structure(simulated)}
    head = (["centroid-aligned", "across the ray", "along the ray", "similarity-aligned"]
            + [f"similarity-aligned, averaged +-{h}" for h in HALF_WINDOWS] + [f"corr. lag {k}" for k in LAGS])
    print("| detector | " + " | ".join(head) + " |")
    print("| --- |" + " ---: |" * len(head))
    for name, r in rows.items():
        vals = [r["centroid"], r["across"], r["along"], r["similarity"]] + [r[f"avg {h}"] for h in HALF_WINDOWS]
        print(f"| {name} | " + " | ".join(f"{v:.2f}" for v in vals) + " | "
              + " | ".join(f"{r[f'lag {k}']:.2f}" for k in LAGS) + " |")


if __name__ == "__main__":
    main()
