"""Angular cross-correlation PIV: calibration, polar unwrapping, correlation and the stage."""
