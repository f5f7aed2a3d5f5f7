"""LabeledSequence: one annotated hand sequence of a dataset (HO3D, DexYCB) in our conventions.

The loaders (evaluate/ho3d.py, evaluate/dexycb.py) convert the datasets' own
conventions at the boundary, so everything here is OpenCV camera frame, metres,
OpenPose joint order, MANO ``flat_hand_mean=True`` hand poses.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from handmotion.geometry.rotations import axis_angle_to_rotmat, rotmat_to_axis_angle
from handmotion.motion.motion import HandMotion

#: OpenGL camera (y up, z backwards) <-> OpenCV camera (y down, z forwards); its own inverse.
OPENGL_TO_OPENCV = torch.diag(torch.tensor([1.0, -1.0, -1.0], dtype=torch.float64))


@dataclass
class LabeledSequence:
    """One hand in one camera's frames.

    name: dataset-unique id; side: 'right'/'left'; fps; K (3, 3) float64; image_size
    (w, h); image_paths: T image files (may be empty); joints_cam (T, 21, 3) float64
    metres, OpenPose order (zeros where ``valid`` is False); valid (T,) bool frames with
    an annotation; motion: the annotated MANO parameters as a HandMotion (camera
    frame, ``side``; invalid frames hold zeros, ``motion.valid`` = ``valid``).
    """

    name: str
    side: str
    fps: float
    K: np.ndarray
    image_size: tuple[int, int]
    image_paths: list[Path]
    joints_cam: torch.Tensor
    valid: torch.Tensor
    motion: HandMotion

    @property
    def num_frames(self) -> int:
        return int(self.joints_cam.shape[0])


def rigid_change_of_frame(
    global_orient: torch.Tensor, transl: torch.Tensor, root_joint: torch.Tensor, R: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """MANO parameters of the same hand seen in a rotated frame ``x' = R x``.

    The model rotates about its root joint ``J0`` (``root_joint`` (3,), the rest wrist of
    the track's shape): ``x = R_o (v - J0) + J0 + t``, so ``R_o' = R R_o`` and
    ``t' = R (J0 + t) - J0``. global_orient (T, 3), transl (T, 3) -> both (T, 3).
    """
    orient = rotmat_to_axis_angle(R @ axis_angle_to_rotmat(global_orient))
    return orient, (root_joint + transl) @ R.T - root_joint
