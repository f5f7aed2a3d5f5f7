"""handmotion.evaluate."""
