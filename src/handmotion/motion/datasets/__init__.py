"""Motion datasets: AMASS and GRAB hand motion capture, recorded 21-joint trajectories.

Each reader yields right-hand ``HandMotion`` objects at 30 fps (left hands mirrored in)
whose ``meta['source']`` names the source sequence; ``handmotion.motion.prepare``
turns them into a ``ClipSet``.
"""

from handmotion.motion.datasets.amass import DEFAULT_SUBSETS, iter_amass, load_amass_hands
from handmotion.motion.datasets.grab import iter_grab, load_grab_hands
from handmotion.motion.datasets.trajectories import (
    LEAP_VALIDATION_RECORDINGS,
    JointTrajectory,
    load_joint_trajectory,
    resample_trajectory,
    trajectory_to_motion,
)

__all__ = [
    "DEFAULT_SUBSETS",
    "LEAP_VALIDATION_RECORDINGS",
    "JointTrajectory",
    "iter_amass",
    "iter_grab",
    "load_amass_hands",
    "load_grab_hands",
    "load_joint_trajectory",
    "resample_trajectory",
    "trajectory_to_motion",
]
