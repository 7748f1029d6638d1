"""Frames of the cell's free surface: readers for recordings (video, images, TIFF, HDF5)."""
