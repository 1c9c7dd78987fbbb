"""Decoded scenario -> training samples: pair selection, neighbours, frames, map chunks."""
