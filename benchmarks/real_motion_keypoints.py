"""Where the built-in hand's keypoints sit against the Leap tracker's (issue 12).

IK (``fit_ik``, free betas per track) on the recorded joints of the training split
(the recordings the shipped prior was trained on; the validation split is not used),
then per keypoint the residual (recorded minus model, mm) split into its component
along the keypoint's bone (parent keypoint -> keypoint) and across it. A constant
per-keypoint offset could remove at most the mean; what remains is pose-dependent.

    PYTHONPATH=src python benchmarks/real_motion_keypoints.py
"""

from __future__ import annotations

import torch

from handmotion.evaluate.benchmark import shared_data_root
from handmotion.geometry.rotations import axis_angle_to_rotmat
from handmotion.evaluate.real_motion import FINGER_CHAINS, load_recording
from handmotion.hand import load_hand_model
from handmotion.hand.joints import OPENPOSE_JOINT_NAMES
from handmotion.motion.datasets.trajectories import leap_training_recordings
from handmotion.motion.ik import fit_ik


def main() -> None:
    folder = shared_data_root() / "real_motion" / "leap"
    names = leap_training_recordings(folder)
    model = load_hand_model("openhand", side="right")
    parent = {}
    for chain in FINGER_CHAINS.values():
        for a, b in zip(chain[:-1], chain[1:]):
            parent[b] = a
    res, along, local = [], [], []
    for name in names:
        traj = load_recording(folder / f"{name}.npz")
        fit = fit_ik(traj.joints, model, joint_weights=traj.joint_mask.to(torch.float64))
        with torch.no_grad():
            pred = fit.motion.joints(model).to(torch.float64)
        r = (traj.joints - pred) * 1e3
        res.append(r)
        R = axis_angle_to_rotmat(fit.motion.global_orient.to(torch.float64))
        local.append(torch.einsum("tji,tkj->tki", R, r))  # residual in the hand's root frame
        ax = torch.zeros_like(r)
        for k, p in parent.items():
            d = pred[:, k] - pred[:, p]
            ax[:, k] = d / d.norm(dim=-1, keepdim=True)
        along.append((r * ax).sum(-1))
    r, a, loc = torch.cat(res), torch.cat(along), torch.cat(local)
    print(f"training split: {len(names)} recordings, {r.shape[0]} frames at 30 fps")
    print("| keypoint | RMS residual (mm) | mean along bone (mm) | SD along bone (mm) | RMS across bone (mm) | "
          "mean in root frame, norm (mm) | RMS after removing that mean (mm) |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    for k in range(1, 21):
        rms = float(r[:, k].norm(dim=-1).pow(2).mean().sqrt())
        mean_root = loc[:, k].mean(0)
        left = float((loc[:, k] - mean_root).norm(dim=-1).pow(2).mean().sqrt())
        if k in parent:
            across = float((r[:, k].norm(dim=-1) ** 2 - a[:, k] ** 2).clamp(min=0).mean().sqrt())
            bone = f"{float(a[:, k].mean()):+.2f} | {float(a[:, k].std()):.2f} | {across:.2f}"
        else:
            bone = "- | - | -"
        print(f"| {OPENPOSE_JOINT_NAMES[k]} | {rms:.2f} | {bone} | {float(mean_root.norm()):.2f} | {left:.2f} |")

if __name__ == "__main__":
    main()
