"""handmotion.prior."""
