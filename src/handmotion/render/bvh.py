"""BVH (Biovision hierarchy) export of one fitted hand track, written with ``bvhio``.

Skeleton: the 16 MANO joints (``MANO_JOINT_NAMES``: wrist; index1-3, middle1-3,
pinky1-3, ring1-3, thumb1-3, each finger from the palm outwards) with one ``End
Site`` per finger at its fingertip. The rest pose is the flat hand (``hand_pose = 0``,
MANO's flat_hand_mean convention) with the track's shape: joint offsets are
``J_j - J_parent`` of ``model.rest_joints(betas)``, the end sites the fingertip
vertices of the shaped rest mesh relative to each finger's third joint. Rest joint
frames are aligned with the file's axes, so a joint's channels are exactly its
``hand_pose`` rotation (the root's: ``global_orient``) in that frame.

Axes: the y-up frame of ``hand.glb``: the OpenCV camera frame turned 180 degrees
about x (x right, y up, z towards the viewer). Each camera-frame rotation ``R``
is written as ``C R C^T`` and each position as ``C p`` with ``C = diag(1, -1, -1)``.
The root's position channels are the wrist's position ``C (transl + J_wrist)``.

Rotation channels: ``Zrotation Xrotation Yrotation`` in degrees, intrinsic
(``R = Rz Rx Ry``), the usual BVH order; its middle axis (x) is the one hand joints
turn least about, away from gimbal lock. Units: metres or centimetres (``units``).
Frame 0 is the track's first frame (``motion.meta["first_frame"]``: the video frame
it starts at); one frame per motion frame at ``1 / motion.fps`` seconds.

A left track is written with the left model: the mirrored skeleton and the left
hand's own rotations, a left hand. Fingertips in the BVH follow their finger's
third joint rigidly; the hand layer's tips are skinned vertices, a few millimetres
apart when the finger bends.
"""

from __future__ import annotations

import os

from pyglm import glm
import numpy as np
import torch
from bvhio import BvhContainer, BvhJoint, writeBvh
from SpatialTransform import Pose

from handmotion.geometry.rotations import axis_angle_to_rotmat, rotmat_to_quat_xyzw
from handmotion.hand.joints import FINGERTIP_NAMES, MANO_JOINT_NAMES, MANO_PARENTS
from handmotion.hand.layer import HandModel
from handmotion.hand.lbs import shape_blend
from handmotion.io import atomic_path
from handmotion.motion.motion import HandMotion

#: BVH length unit -> metres per unit.
BVH_UNITS = {"m": 1.0, "cm": 0.01}
#: Rotation channels of every joint (intrinsic order, R = Rz Rx Ry).
ROTATION_CHANNELS = ("Zrotation", "Xrotation", "Yrotation")
POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")
#: OpenCV camera frame -> the file's y-up frame (180 degrees about x, as hand.glb's root node).
CAMERA_TO_BVH = np.diag([1.0, -1.0, -1.0])
#: Numbers are written with this many decimals.
DECIMALS = 9


def _finger_end_joints() -> dict[str, str]:
    """Fingertip name -> the MANO joint its end site hangs from (``"{finger}3"``)."""
    return {tip: tip.replace("_tip", "3") for tip in FINGERTIP_NAMES}


def bvh_rest_pose(motion: HandMotion, model: HandModel) -> tuple[np.ndarray, np.ndarray]:
    """The file's rest pose in metres, camera frame: joints (16, 3) in MANO order and
    fingertips (5, 3) in ``FINGERTIP_NAMES`` order (shaped by ``motion.betas``)."""
    betas = motion.betas.detach().to("cpu", torch.float64)
    rest = model.rest_joints(betas.to(model.shapedirs.dtype)).detach().cpu().double().numpy()
    tips = model.fingertip_vertex_ids.cpu()
    v_tips = model.v_template.detach().cpu().double()[tips] + shape_blend(betas, model.shapedirs.detach().cpu().double()[tips])
    return rest, v_tips.numpy()


def export_bvh(path: str | os.PathLike, motion: HandMotion, model: HandModel, units: str = "m") -> None:
    """Write one track as a BVH file (atomically); see the module docstring for the conventions.

    Args:
        path: output .bvh file.
        motion: the track (T frames; any side).
        model: the hand model of the motion's side (its rest joints and fingertips).
        units: ``"m"`` or ``"cm"``, the length unit of offsets and positions.
    """
    if units not in BVH_UNITS:
        raise ValueError(f"BVH units must be one of {sorted(BVH_UNITS)}, got {units!r}")
    if getattr(model, "side", motion.side) != motion.side:
        raise ValueError(f"motion is a {motion.side} hand but the model is {model.side}; load the {motion.side} model")
    if len(motion) == 0:
        raise ValueError("export_bvh: the motion has no frames")
    scale = 1.0 / BVH_UNITS[units]
    rest_cam, tips_cam = bvh_rest_pose(motion, model)
    rest, tips = rest_cam @ CAMERA_TO_BVH.T * scale, tips_cam @ CAMERA_TO_BVH.T * scale
    axis_angle = torch.cat([motion.global_orient[:, None], motion.hand_pose], 1).detach().cpu().double()
    C = torch.from_numpy(CAMERA_TO_BVH)
    quats = rotmat_to_quat_xyzw(C @ axis_angle_to_rotmat(axis_angle) @ C.T).numpy()  # (T, 16, 4)
    root_position = (motion.transl.detach().cpu().double().numpy() + rest_cam[0]) @ CAMERA_TO_BVH.T * scale

    joints = []
    for j, name in enumerate(MANO_JOINT_NAMES):
        parent = MANO_PARENTS[j]
        joint = BvhJoint(name, glm.vec3(*(rest[j] - (rest[parent] if parent >= 0 else 0.0))))
        joint.Channels = list(POSITION_CHANNELS + ROTATION_CHANNELS if parent < 0 else ROTATION_CHANNELS)
        for t in range(len(motion)):
            x, y, z, w = quats[t, j]
            position = glm.vec3(*root_position[t]) if parent < 0 else glm.vec3(joint.Offset)
            joint.Keyframes.append(Pose(position, glm.quat(w, x, y, z)))
        if parent >= 0:
            joints[parent].Children.append(joint)
        joints.append(joint)
    for tip, end_joint in _finger_end_joints().items():
        j = MANO_JOINT_NAMES.index(end_joint)
        joints[j].EndSite = glm.vec3(*(tips[FINGERTIP_NAMES.index(tip)] - rest[j]))
    container = BvhContainer(joints[0], len(motion), 1.0 / float(motion.fps))
    with atomic_path(path, suffix=".bvh") as tmp:
        writeBvh(str(tmp), container, percision=DECIMALS)
