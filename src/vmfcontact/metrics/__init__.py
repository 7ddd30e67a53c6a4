"""Metrics: sparsification curves (AUSC/AUSE), angular errors, Wilson intervals of success rates."""

from vmfcontact.metrics.proportion import percent_with_interval, wilson_interval
from vmfcontact.metrics.sparsification import (
    Sparsification,
    angular_error_deg,
    default_fractions,
    gap_interval,
    max_mean_angle_deg,
    plot_sparsification,
    sparsification,
)

__all__ = [
    "Sparsification",
    "sparsification",
    "default_fractions",
    "angular_error_deg",
    "plot_sparsification",
    "gap_interval",
    "max_mean_angle_deg",
    "wilson_interval",
    "percent_with_interval",
]
