"""Metrics: sparsification curves (AUSC/AUSE) and angular errors."""

from vmfcontact.metrics.sparsification import (
    Sparsification,
    angular_error_deg,
    default_fractions,
    plot_sparsification,
    sparsification,
)

__all__ = ["Sparsification", "sparsification", "default_fractions", "angular_error_deg", "plot_sparsification"]
