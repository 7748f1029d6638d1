"""The fluctuating band model: lattice, compiled kernels and their validating API."""

from granflow.band.lattice import Lattice
from granflow.band.model import (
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

__all__ = [
    "ZONE_ORDER", "Band", "Lattice", "PointResult", "bulk_centres", "deterministic_band",
    "minimum_band", "profile_from_counts", "recorded_slips", "simulate_point", "simulate_seeded",
    "simulate_to_precision",
    "stream_state", "zone_fractions_from_counts", "zones_from_routes",
]
