"""Hand motion: the HandMotion container, datasets, inverse kinematics, the procedural generator, prior features."""

from handmotion.motion.motion import HandMotion

__all__ = ["HandMotion"]
