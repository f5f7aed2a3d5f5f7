"""handmotion.observe."""
