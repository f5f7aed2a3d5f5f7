"""handmotion.render."""
