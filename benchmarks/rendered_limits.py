"""Which evidence limits the rendered protocol's fit (issue 12, diagnosis on the tuning split).

The rendered protocol's hand is the built-in hand itself, so its truth gives every
ingredient of the evidence exactly. This script takes the tuning renders of
``rendered_tuning.py`` (its cache: the fitted track's Observations, the rendered joints
and the occluder mask per recording), keeps the tracks fitted as right hands (the
rendered side; a wrong side is another matter) and refits them with the ``default``
preset after replacing one ingredient of MediaPipe's evidence at a time, on the frames it
detected (the gaps stay where the detector left them):

- ``true 2D``: the keypoints are the rendered joints projected through the track's K;
- ``true 3D``: the landmarks are the rendered joints about their centroid (metres,
  camera axes: MediaPipe's world-landmark convention);
- ``true 2D and 3D``: both, with MediaPipe's keypoint confidences (zero where the
  test-time-augmentation views disagree by 4 px or more; the script prints how often),
  and ``... every keypoint confident``: both with confidence 1 on the detected
  frames (the fit's floor: the model represents the truth exactly, so what remains is
  the shape prior, the gaps and the optimisation);
- ``true shape``: MediaPipe's evidence, the initial shape fixed at the rendered hand's
  betas (``rendered.recording_motion``, the motion the protocol renders);
- ``on every frame``: exact evidence on the frames MediaPipe missed too (no gaps); with
  ``pose residual 1 / 0.3``, stage 2's pose residual held ten times more lightly
  (``LIGHT_RESIDUAL``; the preset's 10 / 3 were chosen on noisy evidence);
- ``errors shuffled in time``: the rendered joints plus MediaPipe's own errors (2D and
  3D together, with the frame's keypoint confidences) taken from another detected frame of
  the same track, drawn by a seeded permutation: the same error sizes and confidences,
  without their persistence from frame to frame.

Printed per variant: PA-MPJPE (mm) of the per-frame estimate (IK on the landmarks,
detected frames) and of the fit (the same detected frames, all frames, and the occluder's
frames), pooled over the right-fitted tracks, and the ratio of the fit over all frames to
the per-frame estimate (the protocol's target is 0.8).

    PYTHONPATH=src python benchmarks/rendered_limits.py --cache out/cache/rendered_tuning/<tracker id>
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import numpy as np
import torch

from handmotion.evaluate.rows import pooled_joint_metrics
from handmotion.fit import fit, preset
from handmotion.fit import init as fit_init
from handmotion.geometry.camera import project_points
from handmotion.observe.observations import Observations
from handmotion.rendered import recording_motion

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fit_variants import pick, replace_stage  # noqa: E402
from rendered_tuning import collect, load_split  # noqa: E402

#: Seed of the permutation that shuffles MediaPipe's errors in time.
SHUFFLE_SEED = 0
#: The lighter pose residual of the last variant (stage 2's ``residual`` and ``residual_smooth``; default 10 / 3).
LIGHT_RESIDUAL = {"residual": 1.0, "residual_smooth": 0.3}


@dataclasses.dataclass(frozen=True)
class Variant:
    """What a row replaces (module docstring): the 2D keypoints and / or 3D landmarks by the
    truth (``true_2d``, ``true_3d``), with confidence 1 (``confident``) and on every frame
    (``every_frame``); the initial shape by the truth's (``true_shape``); MediaPipe's errors
    moved in time (``shuffled``); stage 2's pose residual held by ``LIGHT_RESIDUAL``
    (``light_residual``)."""

    true_2d: bool = False
    true_3d: bool = False
    confident: bool = False
    every_frame: bool = False
    true_shape: bool = False
    shuffled: bool = False
    light_residual: bool = False


EXACT = Variant(true_2d=True, true_3d=True, confident=True)
VARIANTS = {
    "MediaPipe (shipped)": Variant(),
    "true 2D": Variant(true_2d=True),
    "true 3D": Variant(true_3d=True),
    "true 2D and 3D": Variant(true_2d=True, true_3d=True),
    "true 2D and 3D, every keypoint confident": EXACT,
    "true shape": Variant(true_shape=True),
    "errors shuffled in time": Variant(shuffled=True),
    "true 2D and 3D on every frame, every keypoint confident": dataclasses.replace(EXACT, every_frame=True),
    "true 2D and 3D on every frame, every keypoint confident, pose residual 1 / 0.3":
        dataclasses.replace(EXACT, every_frame=True, light_residual=True),
}


def true_keypoints(obs: Observations, gt: np.ndarray) -> np.ndarray:
    """(T, 21, 2) px: the rendered joints ``gt`` (T, 21, 3, camera frame, metres) projected by the track's K."""
    return project_points(torch.tensor(gt, dtype=torch.float64), torch.tensor(obs.K, dtype=torch.float64)).numpy()


def true_landmarks(gt: np.ndarray) -> np.ndarray:
    """(T, 21, 3) metres: the rendered joints ``gt`` (T, 21, 3) about their per-frame centroid (camera axes)."""
    return gt - gt.mean(axis=1, keepdims=True)


def with_evidence(obs: Observations, keypoints: np.ndarray, landmarks: np.ndarray,
                  confidence: np.ndarray | None = None) -> Observations:
    """``obs`` with ``keypoints`` (T, 21, 2) px and ``landmarks`` (T, 21, 3) m on its detected
    frames (zeros elsewhere, as stored) and, if given, ``confidence`` (T, 21)."""
    present = obs.present[:, None, None]
    return obs.replace(keypoints2d_px=np.where(present, keypoints, obs.keypoints2d_px),
                       landmarks3d=np.where(present, landmarks, obs.landmarks3d),
                       confidence=obs.confidence if confidence is None else confidence)


def shuffled_errors(obs: Observations, gt: np.ndarray, seed: int) -> Observations:
    """The truth ``gt`` (T, 21, 3) plus MediaPipe's 2D and 3D errors (and keypoint
    confidences) of another detected frame of the track (one seeded permutation of the
    detected frames)."""
    kp, lm = true_keypoints(obs, gt), true_landmarks(gt)
    frames = np.flatnonzero(obs.present)
    perm = np.random.default_rng(seed).permutation(frames)
    kp_new, lm_new, conf = kp.copy(), lm.copy(), obs.confidence.copy()
    kp_new[frames] = kp[frames] + (obs.keypoints2d_px - kp)[perm]
    lm_new[frames] = lm[frames] + (obs.landmarks3d - lm)[perm]
    conf[frames] = obs.confidence[perm]
    return with_evidence(obs, kp_new, lm_new, conf)


def evidence(variant: Variant, obs: Observations, gt: np.ndarray) -> Observations:
    """The track's Observations with what ``variant`` replaces replaced (``gt``: (T, 21, 3) m)."""
    if variant.shuffled:
        return shuffled_errors(obs, gt, SHUFFLE_SEED)
    if variant.every_frame:
        obs = obs.replace(present=np.ones_like(obs.present))
    kp = true_keypoints(obs, gt) if variant.true_2d else obs.keypoints2d_px
    lm = true_landmarks(gt) if variant.true_3d else obs.landmarks3d
    confidence = np.broadcast_to(obs.present[:, None], obs.confidence.shape).astype(np.float64) if variant.confident else None
    return with_evidence(obs, kp, lm, confidence)


def fit_variant(variant: Variant, rec: dict, folder: Path, prior, model):
    """The ``default`` fit of cached recording ``rec`` (``rendered_tuning.detect_split``) as
    ``variant`` says; ``folder``: the Leap recordings (for the true shape)."""
    obs = evidence(variant, rec["obs"], rec["gt"].numpy())
    config = replace_stage(preset("default"), "stage2", **LIGHT_RESIDUAL) if variant.light_residual else preset("default")
    if not variant.true_shape:
        return fit(obs, prior=prior, config=config, model=model)
    betas = recording_motion(rec["name"], folder, model).betas.detach().double()
    ik = fit_init.ik_from_landmarks  # the initial IK, its shape held at the truth's

    def ik_with_true_shape(*args, **kwargs):
        return ik(*args, **{**kwargs, "betas": betas})

    fit_init.ik_from_landmarks = ik_with_true_shape
    try:
        return fit(obs, prior=prior, config=config, model=model)
    finally:
        fit_init.ik_from_landmarks = ik


def main() -> None:
    args, folder, model, prior, recs = load_split()
    recs = [r for r in recs if r["obs"].side == "right"]
    conf = np.concatenate([r["obs"].confidence[r["obs"].present].ravel() for r in recs])
    print(f"\ntuning split, the {len(recs)} tracks fitted as right hands; keypoints of the detected frames with "
          f"confidence 0: {np.mean(conf == 0):.0%}; PA-MPJPE (mm) against the rendered joints\n")
    print("| evidence | per-frame (detected frames) | fit, detected frames | fit, all frames | fit, occluded frames | "
          "fit (all) / per-frame | s |\n| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    for name, variant in pick(VARIANTS, args.variants).items():
        t0 = time.perf_counter()
        results = (fit_variant(variant, r, folder, prior, model) for r in recs)
        fits, inits, gts, detected, occluded, _ = collect(recs, results, model)
        per_frame = pooled_joint_metrics(inits, gts, detected)["PA-MPJPE"]
        fitted = pooled_joint_metrics(fits, gts, [torch.ones_like(m) for m in detected])["PA-MPJPE"]
        fitted_occ = pooled_joint_metrics(fits, gts, occluded)["PA-MPJPE"]
        fitted_det = pooled_joint_metrics(fits, gts, detected)["PA-MPJPE"]
        print(f"| {name} | {per_frame:.2f} | {fitted_det:.2f} | {fitted:.2f} | {fitted_occ:.2f} | {fitted / per_frame:.2f} | "
              f"{time.perf_counter() - t0:.0f} |", flush=True)


if __name__ == "__main__":
    main()
