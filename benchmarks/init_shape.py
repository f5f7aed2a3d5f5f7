"""How good is the initial shape that the fit takes from a detector's landmarks (issue 12)?

On the real-motion training split (the 16 recordings the shipped prior was trained on,
first 4 s, the protocol's simulated detector, seed 0), each track's initial betas come
from ``fit.init.initialize`` (IK on the noisy landmarks) with each
``FitConfig.init_shape_sd_m`` of ``INIT_SHAPES``; the recorded (clean) joints are then
fitted by IK with those betas held fixed. Printed: that IK's PA-MPJPE against the
recorded joints (the real-motion protocol's IK floor, at the initial shape instead of the
clean joints' own), beside the floor itself (betas fitted to the clean joints) and the
mean hand (zero betas), and the mean |beta| of the initial shapes.

    PYTHONPATH=src python benchmarks/init_shape.py
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch

from handmotion.evaluate import real_motion as rm
from handmotion.evaluate.rows import pooled_joint_metrics
from handmotion.fit.init import initialize
from handmotion.hand import load_hand_model
from handmotion.motion.datasets.trajectories import leap_training_recordings
from handmotion.runtime import shared_data_root

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fit_variants import INIT_SHAPE_SD_M  # noqa: E402

#: Row name -> ``FitConfig.init_shape_sd_m`` (None: the IK's own shape fit).
INIT_SHAPES = {"the IK's own shape fit (None)": None,
               **{f"noise-corrected bone lengths, {1000 * s:g} mm": s for s in INIT_SHAPE_SD_M}}


def main() -> None:
    folder = shared_data_root() / "real_motion" / "leap"
    names = leap_training_recordings(folder)
    model = load_hand_model("openhand", side="right")
    seqs = rm.real_sequences(folder, names, sim=rm.DetectorSim(), max_seconds=4.0)

    def floor(betas: list[torch.Tensor | None]) -> float:
        preds = [rm.ik_floor(s, model, b) for s, b in zip(seqs, betas)]
        frames = [torch.ones(s.gt_joints.shape[0], dtype=torch.bool) for s in seqs]
        return pooled_joint_metrics(preds, [s.gt_joints for s in seqs], frames,
                                    joint_masks=[s.joint_mask for s in seqs], root=rm.ROOT)["PA-MPJPE"]

    print(f"real-motion training split: {len(seqs)} recordings, first 4 s\n")
    print("| betas of the recorded joints' IK | PA-MPJPE (mm) | mean abs beta 0..9 |\n| --- | ---: | --- |")
    print(f"| fitted to the clean joints (the IK floor) | {floor([None] * len(seqs)):.2f} | - |")
    print(f"| zero (the mean hand) | {floor([torch.zeros(model.num_betas, dtype=torch.float64)] * len(seqs)):.2f} | 0 |")
    for name, sd in INIT_SHAPES.items():
        betas = [initialize(s.observations, model, shape_sd_m=sd).motion.betas for s in seqs]
        mean_abs = np.abs(torch.stack(betas).numpy()).mean(0)
        print(f"| the initial shape, {name} | {floor(betas):.2f} | {' '.join(f'{v:.1f}' for v in mean_abs)} |", flush=True)


if __name__ == "__main__":
    main()
