"""Calibrated keypoint offsets, tried (issue 12, "keypoint definitions"): does the fit gain
when the hand model's keypoints are moved to where a detector puts them?

A keypoint's offset is a constant vector (metres) in the frame of the bone that ends at it
(the global rotation of its parent joint; the palm for the wrist, the MCPs and the thumb
CMC), added to the model's joint or fingertip vertex wherever the fitter poses joints.
Calibrated on one half of a tuning split and scored on the other half, both ways round
(two-fold cross-validation; the reporting splits are not used):

- **Leap** (the real-motion protocol's detector): the training-split recordings, offsets
  from IK on the recorded joints (mean residual in the bone frames); scored with the
  protocol's simulated detector (first 4 s, ``default`` preset), the fitted keypoints
  with the offsets against the recorded joints (the ground truth's own definition).
- **MediaPipe** (the product's detector): the rendered protocol's tuning split (the cache
  of ``rendered_tuning.py``, tracks fitted as right hands), offsets by least squares on
  MediaPipe's 2D keypoints against the rendered joints projected (their 3D world landmarks
  are off by centimetres in scale and depth); scored as that protocol does: the fitted
  skeleton (no offsets) against the rendered joints.

    PYTHONPATH=src python benchmarks/rendered_tuning.py --variants none   # fills the cache once
    PYTHONPATH=src python benchmarks/keypoint_offsets.py
"""

from __future__ import annotations

import argparse
import copy
import pickle
import sys
from pathlib import Path

import torch

from handmotion.evaluate import real_motion as rm
from handmotion.evaluate.rows import pooled_joint_metrics
from handmotion.fit import fit, preset
from handmotion.geometry.camera import project_points
from handmotion.geometry.rotations import axis_angle_to_rotmat
from handmotion.hand import load_hand_model
from handmotion.hand.joints import MANO_JOINT_NAMES, MANO_PARENTS, OPENPOSE_JOINT_NAMES
from handmotion.hand.layer import HandModel
from handmotion.hand.lbs import forward_kinematics
from handmotion.motion.datasets.trajectories import LEAP_VALIDATION_RECORDINGS, leap_training_recordings
from handmotion.motion.ik import fit_ik
from handmotion.prior import load_prior
from handmotion.rendered import fitted_joints
from handmotion.runtime import shared_data_root

sys.path.insert(0, str(Path(__file__).resolve().parent))
from rendered_tuning import DEFAULT_CACHE  # noqa: E402


def _bone_joint(name: str) -> int:
    """The MANO joint (index into MANO_JOINT_NAMES) whose global rotation carries the offset
    of keypoint ``name``: the joint that rotates the bone ending at it (the root for the
    wrist, the finger's third joint for a tip)."""
    if name.endswith("_tip"):
        return MANO_JOINT_NAMES.index(name[: -len("_tip")] + "3")
    return max(MANO_PARENTS[MANO_JOINT_NAMES.index(name)], 0)


#: (21,) per OpenPose keypoint, the MANO joint that carries its offset (``_bone_joint``).
BONES = torch.tensor([_bone_joint(n) for n in OPENPOSE_JOINT_NAMES])


class OffsetHand(HandModel):
    """A HandModel whose posed keypoints (..., 21, 3) carry ``keypoint_offsets`` (21, 3,
    metres) in their bones' frames (``BONES``); built by ``with_offsets``. The forward
    kinematics runs a second time for the bones' rotations: this is a diagnostic, not the
    fitter's path."""

    def joints_from_rotmats(self, rotmats, betas, transl=None):
        joints = super().joints_from_rotmats(rotmats, betas, transl)
        _, G = forward_kinematics(self.rest_joints(betas.to(rotmats.dtype)), rotmats, self._parents)
        return joints + torch.einsum("...kij,kj->...ki", G[..., BONES, :, :], self.keypoint_offsets.to(joints))


def with_offsets(model: HandModel, offsets: torch.Tensor) -> OffsetHand:
    """A copy of ``model`` whose keypoints carry ``offsets`` (21, 3, metres)."""
    out = copy.deepcopy(model)
    out.__class__ = OffsetHand
    out.keypoint_offsets = offsets
    return out


def bone_rotations(model: HandModel, motion) -> torch.Tensor:
    """(T, 21, 3, 3) the global rotation of each keypoint's bone for a Motion."""
    local = axis_angle_to_rotmat(torch.cat([motion.global_orient[:, None], motion.hand_pose], 1).to(torch.float64))
    _, G = forward_kinematics(model.rest_joints(motion.betas.to(torch.float64)), local, model._parents)
    return G[:, BONES]


def leap_offsets(model: HandModel, folder: Path, names: list[str]) -> torch.Tensor:
    """(21, 3) mean of the recorded-minus-IK residual in the bones' frames (wrist: 0, it is
    Leap's palm centre and masked)."""
    local = []
    for name in names:
        traj = rm.load_recording(folder / f"{name}.npz")
        ik = fit_ik(traj.joints, model, joint_weights=traj.joint_mask.to(torch.float64))
        with torch.no_grad():
            res = traj.joints - ik.motion.joints(model).to(torch.float64)
            local.append(torch.einsum("tkji,tkj->tki", bone_rotations(model, ik.motion), res))
    out = torch.cat(local).mean(0)
    out[0] = 0.0
    return out


def mediapipe_offsets(model: HandModel, recs: list[dict]) -> torch.Tensor:
    """(21, 3) least-squares offsets that move the rendered joints' projections onto
    MediaPipe's 2D keypoints (confidence-weighted, linearised projection)."""
    AtA, Atb = torch.zeros(21, 3, 3, dtype=torch.float64), torch.zeros(21, 3, dtype=torch.float64)
    for r in recs:
        gt, obs = r["gt"].to(torch.float64), r["obs"]
        ik = fit_ik(gt, model)
        G = bone_rotations(model, ik.motion)
        K = torch.as_tensor(obs.K, dtype=torch.float64)
        x, y, z = gt.unbind(-1)
        jac = torch.zeros(*gt.shape[:-1], 2, 3, dtype=torch.float64)  # d pixel / d point (no skew)
        jac[..., 0, 0], jac[..., 0, 2] = K[0, 0] / z, -K[0, 0] * x / z**2
        jac[..., 1, 1], jac[..., 1, 2] = K[1, 1] / z, -K[1, 1] * y / z**2
        A = jac @ G
        w = torch.as_tensor(obs.confidence, dtype=torch.float64)[..., None, None]
        res = torch.as_tensor(obs.keypoints2d_px, dtype=torch.float64) - project_points(gt, K)
        AtA += (w * A.transpose(-1, -2) @ A).sum(0)
        Atb += (w[..., 0] * (A.transpose(-1, -2) @ res[..., None])[..., 0]).sum(0)
    return torch.linalg.solve(AtA, Atb)


def leap_fold(model, folder, calib: list[str], test: list[str], config) -> dict[str, tuple[float, float, float]]:
    """Calibrate on ``calib``, score on ``test``: per keypoint definition (label), the IK
    floor, stage 2's PA-MPJPE and its PA-MPJPE inside the gaps (mm)."""
    seqs = rm.real_sequences(folder, test, sim=rm.DetectorSim(), max_seconds=4.0)
    every = [torch.ones(s.gt_joints.shape[0], dtype=torch.bool) for s in seqs]
    out = {}
    for label, m in (("model keypoints", model), ("Leap offsets", with_offsets(model, leap_offsets(model, folder, calib)))):
        floor = rm.evaluate_rows(seqs, ["ik-floor"], m)["ik-floor"]["metrics"]["PA-MPJPE"]
        preds = []
        for s in seqs:
            motion = fit(s.observations, config=config, model=m).motion
            with torch.no_grad():
                preds.append(motion.joints(m).to(torch.float64))
        metrics = rm._metrics(preds, seqs, every)
        out[label] = (floor, metrics["PA-MPJPE"], metrics["PA-MPJPE gaps"])
    return out


def mediapipe_fold(model, prior, calib: list[dict], test: list[dict], config) -> dict[str, tuple[float, float]]:
    """Calibrate on ``calib``, score on ``test`` (cached renders): per keypoint definition
    (label), the fit's PA-MPJPE over all frames and over the occluded frames (mm)."""
    out = {}
    for label, m in (("model keypoints", model), ("MediaPipe offsets", with_offsets(model, mediapipe_offsets(model, calib)))):
        preds = [fitted_joints(fit(r["obs"], prior=prior, config=config, model=m), model)["fit"] for r in test]
        gts, occ = [r["gt"] for r in test], [r["occluded"] for r in test]
        out[label] = (pooled_joint_metrics(preds, gts, [torch.ones_like(o) for o in occ])["PA-MPJPE"],
                      pooled_joint_metrics(preds, gts, occ)["PA-MPJPE"])
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cache", type=Path, default=DEFAULT_CACHE, help="rendered_tuning.py's cache")
    ap.add_argument("--only", choices=("leap", "mediapipe"), default=None)
    args = ap.parse_args()
    model, config = load_hand_model("openhand", side="right"), preset("default")
    folder = shared_data_root() / "real_motion" / "leap"
    if args.only != "mediapipe":
        names = leap_training_recordings(folder)
        halves = (names[0::2], names[1::2])
        print("Leap, training split halves", halves, "\n")
        print("| calibrated on -> scored on | keypoints | IK floor (mm) | stage 2 PA-MPJPE (mm) | in gaps (mm) |\n"
              "| --- | --- | ---: | ---: | ---: |")
        for a, b in ((0, 1), (1, 0)):
            for label, (floor, pa, gaps) in leap_fold(model, folder, halves[a], halves[b], config).items():
                print(f"| half {a + 1} -> half {b + 1} | {label} | {floor:.2f} | {pa:.2f} | {gaps:.2f} |", flush=True)
    if args.only != "leap":
        recs = [pickle.loads(p.read_bytes()) for p in sorted(args.cache.glob("*.pkl"))]
        recs = [r for r in recs if r["obs"].side == "right" and r["name"] not in LEAP_VALIDATION_RECORDINGS]
        if not recs:
            raise SystemExit(f"no rendered tuning detections in {args.cache}: run benchmarks/rendered_tuning.py first")
        halves = (recs[0::2], recs[1::2])
        print("\nMediaPipe, rendered tuning split (right-fitted tracks) halves",
              tuple([r["name"] for r in h] for h in halves), "\n")
        print("| calibrated on -> scored on | keypoints | fit PA-MPJPE (mm) | occluded (mm) |\n| --- | --- | ---: | ---: |")
        prior = load_prior("default")
        for a, b in ((0, 1), (1, 0)):
            for label, (pa, occ) in mediapipe_fold(model, prior, halves[a], halves[b], config).items():
                print(f"| half {a + 1} -> half {b + 1} | {label} | {pa:.2f} | {occ:.2f} |", flush=True)


if __name__ == "__main__":
    main()
