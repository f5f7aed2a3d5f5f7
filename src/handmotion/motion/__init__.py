"""handmotion.motion."""
