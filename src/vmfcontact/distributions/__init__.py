"""Distributions over grasp directions: the vMF math and NatPN-style prior/posterior wrappers."""

from vmfcontact.distributions import vmf
from vmfcontact.distributions.natpn import VonMisesFisherPosterior, VonMisesFisherPrior

__all__ = ["vmf", "VonMisesFisherPrior", "VonMisesFisherPosterior"]
