"""Angular cross-correlation PIV: calibration, polar unwrapping, correlation, numba kernels
(the stage is granflow.stages.piv)."""
