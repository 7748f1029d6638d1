"""Synthetic recordings with a known flow: the scene, its numba renderer, its ground truth."""
