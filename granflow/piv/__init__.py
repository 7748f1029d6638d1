"""Angular cross-correlation PIV: `measure(frames, cfg)` -> `PivResult`, omega(r) of a
recording (a path, a numpy array, frames from Python) in memory. Inside: the geometry
(scale and axis) and its rules, calibration from the walls, the flow's witness of a tilt,
polar unwrapping, correlation and its numba kernels, the checks of the recording (time
base, static marks, the drive). The `granflow piv` stage (granflow.stages.piv) writes its
result through granflow.io.piv."""

from granflow.piv.measurement import measure
from granflow.piv.result import PivResult

__all__ = ["PivResult", "measure"]
