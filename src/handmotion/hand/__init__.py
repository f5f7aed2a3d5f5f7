"""handmotion.hand: joint names and orders, the hand model layer (LBS), model loading, mirroring."""

from handmotion.hand.joints import (
    FINGERTIP_VERTEX_IDS,
    MANO21_JOINT_NAMES,
    MANO21_TO_OPENPOSE,
    MANO_JOINT_NAMES,
    MANO_PARENTS,
    MANO_TO_OPENPOSE,
    OPENPOSE_JOINT_NAMES,
    joint_index_map,
)
from handmotion.hand.layer import HandModel, HandOutput
from handmotion.hand.mano import load_hand_model, save_hand_model_npz
from handmotion.hand.mirror import mirror_axis_angle, mirror_hand_model, mirror_hand_params, mirror_points

__all__ = [
    "FINGERTIP_VERTEX_IDS",
    "MANO21_JOINT_NAMES",
    "MANO21_TO_OPENPOSE",
    "MANO_JOINT_NAMES",
    "MANO_PARENTS",
    "MANO_TO_OPENPOSE",
    "OPENPOSE_JOINT_NAMES",
    "HandModel",
    "HandOutput",
    "joint_index_map",
    "load_hand_model",
    "mirror_axis_angle",
    "mirror_hand_model",
    "mirror_hand_params",
    "mirror_points",
    "save_hand_model_npz",
]
