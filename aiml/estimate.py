"""Moved to :mod:`aiml.method.estimate`; this path stays for plugins written against 0.1."""

from aiml.method.estimate import (
    CHUNK,
    BoundLike,
    ErrorBound,
    ErrorEstimate,
    GridExplorationContext,
    as_tensor,
    beta_vector,
    error_estimate,
    fill_distance_bound,
    min_distance,
    outcome_part,
    reachable_mask,
    residual,
)

__all__ = [
    "CHUNK",
    "BoundLike",
    "ErrorBound",
    "ErrorEstimate",
    "GridExplorationContext",
    "as_tensor",
    "beta_vector",
    "error_estimate",
    "fill_distance_bound",
    "min_distance",
    "outcome_part",
    "reachable_mask",
    "residual",
]
