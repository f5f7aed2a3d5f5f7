"""How good is the initial per-frame IK on a detector's landmarks, and how stable (issue 12)?

On the real-motion training split (the 16 recordings the shipped prior was trained on,
first 4 s, the protocol's simulated detector, seed 0), each track is initialised by
``fit.init.initialize`` at the ``default`` preset's initial shape with each
``FitConfig.init_ik_sweeps`` of ``fit_variants.INIT_IK_SWEEPS`` (None: the IK's own warm
starts). Printed per setting, over the frames with an estimate:

- the initial IK's PA-MPJPE against the recorded joints (the protocol's "per-frame IK"
  row, on this split), and the share of frames above ``FAR_MM``;
- its stability: the same landmarks moved by ``NUDGE_M`` (0.01 mm, a seeded normal draw
  per coordinate) are initialised again, and the frames whose hand orientation moves by
  more than ``TURN_DEG`` are counted;
- the IK's seconds for the split.

    PYTHONPATH=src python benchmarks/init_ik.py
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import numpy as np
import torch

from handmotion.evaluate import real_motion as rm
from handmotion.evaluate.metrics import pa_mpjpe
from handmotion.evaluate.rows import pooled_joint_metrics
from handmotion.fit import preset
from handmotion.fit.init import initialize
from handmotion.geometry.rotations import axis_angle_to_rotmat, geodesic_distance
from handmotion.hand import load_hand_model
from handmotion.motion.datasets.trajectories import leap_training_recordings
from handmotion.runtime import shared_data_root

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fit_variants import INIT_IK_SWEEPS  # noqa: E402

#: A frame whose initial PA-MPJPE exceeds this (mm) counts as far off.
FAR_MM = 25.0
#: The nudge of the stability check (metres, standard deviation per coordinate).
NUDGE_M = 1e-5
#: A frame whose initial orientation moves by more than this under the nudge counts as unstable (degrees).
TURN_DEG = 10.0


def main() -> None:
    folder = shared_data_root() / "real_motion" / "leap"
    model = load_hand_model("openhand", side="right")
    seqs = rm.real_sequences(folder, leap_training_recordings(folder), sim=rm.DetectorSim(), max_seconds=4.0)
    shape_sd_m = preset("default").init_shape_sd_m
    nudged = []
    for k, s in enumerate(seqs):
        landmarks = np.asarray(s.observations.landmarks3d)
        noise = np.random.default_rng(k).normal(scale=NUDGE_M, size=landmarks.shape)
        nudged.append(dataclasses.replace(s.observations, landmarks3d=landmarks + noise))
    print(f"real-motion training split: {len(seqs)} recordings, first 4 s, {sum(s.gt_joints.shape[0] for s in seqs)} frames\n")
    print(f"| initial IK | PA-MPJPE (mm) | frames above {FAR_MM:g} mm | frames turned > {TURN_DEG:g} deg by a "
          f"{1000 * NUDGE_M:g} mm nudge | s |\n| --- | ---: | ---: | ---: | ---: |")
    for sweeps in (None, *INIT_IK_SWEEPS):
        tic = time.perf_counter()
        inits = [initialize(s.observations, model, fill_gaps=False, shape_sd_m=shape_sd_m, ik_sweeps=sweeps) for s in seqs]
        seconds = time.perf_counter() - tic
        again = [initialize(o, model, fill_gaps=False, shape_sd_m=shape_sd_m, ik_sweeps=sweeps) for o in nudged]
        with torch.no_grad():
            joints = [i.motion.joints(model).to(torch.float64) for i in inits]
        present = [i.present for i in inits]
        pa = pooled_joint_metrics(joints, [s.gt_joints for s in seqs], present, joint_masks=[s.joint_mask for s in seqs],
                                  root=rm.ROOT)["PA-MPJPE"]
        per_frame = torch.cat([pa_mpjpe(j[m][:, None], s.gt_joints[m][:, None], joint_mask=s.joint_mask[m][:, None])
                               for j, s, m in zip(joints, seqs, present)])  # (frames,) mm
        far = float((per_frame > FAR_MM).double().mean())
        moved = [torch.rad2deg(geodesic_distance(axis_angle_to_rotmat(a.motion.global_orient),
                                                 axis_angle_to_rotmat(b.motion.global_orient)))[a.present & b.present]
                 for a, b in zip(inits, again)]  # degrees
        unstable = int(sum(int((m > TURN_DEG).sum()) for m in moved))
        n = int(sum(int(m.numel()) for m in moved))
        name = "its own warm starts (None)" if sweeps is None else f"{sweeps} sweeps from the neighbours"
        print(f"| {name} | {pa:.2f} | {100 * far:.1f}% | {unstable} of {n} | {seconds:.1f} |", flush=True)


if __name__ == "__main__":
    main()
