"""NatPN-style interfaces (Charpentier et al. 2022) over the functions in :mod:`vmf`.

``VonMisesFisherPrior(mu0, kappa0).update(mu, evidence)`` returns a :class:`VonMisesFisherPosterior`
over the mean direction, whose ``expected_log_likelihood(x, kappa)`` and ``entropy()`` make the Bayesian
loss. These classes hold tensors and delegate every formula to :mod:`vmfcontact.distributions.vmf`.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from vmfcontact.distributions import vmf


@dataclass(frozen=True)
class VonMisesFisherPosterior:
    """vMF posterior over a unit mean direction.

    mean_direction: ``(..., 3)``; concentration: ``(...)`` (>= 0).
    """

    mean_direction: Tensor
    concentration: Tensor

    def expected_log_likelihood(self, x: Tensor, kappa: Tensor) -> Tensor:
        """``E_{mu ~ self}[log vMF(x | mu, kappa)]`` for observations x ``(..., 3)``. Returns ``(...)``."""
        return vmf.expected_log_likelihood(x, self.mean_direction, self.concentration, kappa)

    def entropy(self) -> Tensor:
        """Differential entropy of the posterior (nats), ``(...)``."""
        return vmf.entropy(self.concentration)

    def log_prob(self, x: Tensor) -> Tensor:
        """Posterior log-density of candidate mean directions x ``(..., 3)``."""
        return vmf.log_prob(x, self.mean_direction, self.concentration)

    def sample(self, n: int, generator: torch.Generator | None = None) -> Tensor:
        """``(n, ..., 3)`` samples of the mean direction."""
        return vmf.sample(self.mean_direction, self.concentration, n, generator)


@dataclass(frozen=True)
class VonMisesFisherPrior:
    """Informative vMF prior over the mean direction: ``vMF(mean_direction, concentration)``.

    In vMF-Contact the prior mean is the negated (camera-facing) surface normal and ``concentration = 1``.
    """

    mean_direction: Tensor
    concentration: Tensor | float = 1.0

    def update(self, mu: Tensor, evidence: Tensor, exact: bool = True) -> VonMisesFisherPosterior:
        """Posterior after evidence ``(...)`` pointing along mu ``(..., 3)`` (see
        :func:`vmf.posterior_update`).
        """
        kappa0 = torch.as_tensor(self.concentration, dtype=mu.dtype, device=mu.device)
        mean, conc = vmf.posterior_update(self.mean_direction, kappa0, mu, evidence, exact=exact)
        return VonMisesFisherPosterior(mean, conc)
