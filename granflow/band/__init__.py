"""The fluctuating band model: lattice, compiled kernels and their validating API."""

from granflow.band.lattice import Lattice
from granflow.band.model import (
    ERROR_PER_SLIP,
    ZONE_ORDER,
    Band,
    PointResult,
    bulk_centres,
    deterministic_band,
    minimum_band,
    profile_from_counts,
    recorded_slips,
    simulate_point,
    simulate_seeded,
    simulate_to_precision,
    stream_state,
    zone_fractions_from_counts,
    zones_from_routes,
)

# the version of the band model's results, part of every cached result's key
# (granflow.band.cache): bump it whenever a change to the kernels or to model.py changes
# what a point returns for the same arguments, so that no cached result of the old code is
# read again
MODEL_VERSION = 1

__all__ = [
    "ERROR_PER_SLIP", "MODEL_VERSION", "ZONE_ORDER", "Band", "Lattice", "PointResult",
    "bulk_centres", "deterministic_band", "minimum_band", "profile_from_counts",
    "recorded_slips", "simulate_point", "simulate_seeded", "simulate_to_precision",
    "stream_state", "zone_fractions_from_counts", "zones_from_routes",
]
