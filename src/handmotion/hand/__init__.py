"""handmotion.hand."""
