"""handmotion.motion.datasets."""
