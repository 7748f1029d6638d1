"""Frames of the cell's free surface: readers for recordings, and the synthetic renderer."""
