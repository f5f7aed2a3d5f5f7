"""handmotion.fit."""
