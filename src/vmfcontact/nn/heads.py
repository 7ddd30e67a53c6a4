"""Per-contact prediction heads (paper Fig. 3 (II)): vMF baseline likelihood, approach bins, width, score."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from vmfcontact.gripper import FRANKA

__all__ = ["ContactHeads", "HeadOutput"]


@dataclass
class HeadOutput:
    """Raw per-contact predictions for features ``(B, N', C)``.

    mean: ``(B, N', 3)`` unit baseline direction (the vMF likelihood mean mu_c);
    kappa: ``(B, N')`` likelihood concentration in ``kappa_range`` (aleatoric certainty);
    approach_scores: ``(B, N', T)`` soft bin scores (regress ``a . a_t``, see ``geometry.approach_bins``);
    width: ``(B, N')`` metres in ``(0, max_width)``; score_logit: ``(B, N')`` pre-sigmoid grasp score;
    offset: ``(B, N', 3)`` metres added to the contact position, or None when disabled.
    """

    mean: Tensor
    kappa: Tensor
    approach_scores: Tensor
    width: Tensor
    score_logit: Tensor
    offset: Tensor | None


def _mlp(c_in: int, hidden: int, c_out: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Linear(c_in, hidden), nn.LayerNorm(hidden), nn.ReLU(inplace=True), nn.Linear(hidden, c_out)
    )


class ContactHeads(nn.Module):
    """Pointwise heads on the contact features.

    Args:
        in_dim: feature size C. hidden_dim: width of each head's hidden layer.
        num_bins: approach bins T. max_width: metres (default: the Franka hand's opening).
        kappa_range: bounds of the concentration; parametrised in log space, starting near their geometric
            mean.
        max_offset: metres; ``0`` disables the contact-offset head.
        detach_concentration: the concentration head sees detached features, so its loss (NLL / Bayesian)
            shapes neither the mean nor the encoder (set by ``checkpoint.build_model`` from
            ``loss.mean_loss``).
        concentration_sees_prior: the concentration head also sees ``mu_c . mu_0``, the cosine between the
            (detached) predicted mean and the prior direction (the negated surface normal; ``forward``'s
            ``prior_direction``): how far the prediction strays from the surface's own guess, a strong
            sign of a wrong baseline that the features carry only implicitly.
    """

    def __init__(
        self,
        in_dim: int = 240,
        hidden_dim: int = 128,
        num_bins: int = 19,
        max_width: float = FRANKA.max_width,
        kappa_range: tuple[float, float] = (0.01, 500.0),
        max_offset: float = 0.0,
        detach_concentration: bool = False,
        concentration_sees_prior: bool = False,
    ) -> None:
        super().__init__()
        lo, hi = kappa_range
        if not 0 < lo < hi:
            raise ValueError(f"kappa_range must satisfy 0 < low < high, got {kappa_range}")
        self.log_kappa_lo, self.log_kappa_hi = math.log(lo), math.log(hi)
        self.max_width, self.max_offset, self.num_bins = max_width, max_offset, num_bins
        self.detach_concentration = bool(detach_concentration)
        self.concentration_sees_prior = bool(concentration_sees_prior)
        self.direction = _mlp(in_dim, hidden_dim, 3)  # the mean
        self.concentration = _mlp(in_dim + self.concentration_sees_prior, hidden_dim, 1)
        self.approach = _mlp(in_dim, hidden_dim, num_bins)
        self.width = _mlp(in_dim, hidden_dim, 1)
        self.score = _mlp(in_dim, hidden_dim, 1)
        self.offset = _mlp(in_dim, hidden_dim, 3) if max_offset > 0 else None

    def forward(self, features: Tensor, prior_direction: Tensor | None = None) -> HeadOutput:
        """features ``(B, N', C)``; prior_direction ``(B, N', 3)`` unit (needed with
        ``concentration_sees_prior``, ignored otherwise)."""
        mean = F.normalize(self.direction(features), dim=-1, eps=1e-6)
        inputs = features.detach() if self.detach_concentration else features
        if self.concentration_sees_prior:
            if prior_direction is None or prior_direction.shape != mean.shape:
                got = None if prior_direction is None else tuple(prior_direction.shape)
                raise ValueError(
                    f"concentration_sees_prior: prior_direction must be {tuple(mean.shape)}, got {got}"
                )
            agreement = (mean.detach() * prior_direction).sum(-1, keepdim=True)
            inputs = torch.cat([inputs, agreement.to(inputs.dtype)], dim=-1)
        k = self.concentration(inputs).squeeze(-1)
        log_kappa = self.log_kappa_lo + (self.log_kappa_hi - self.log_kappa_lo) * torch.sigmoid(k)
        offset = None if self.offset is None else self.max_offset * torch.tanh(self.offset(features))
        return HeadOutput(
            mean=mean,
            kappa=log_kappa.exp(),
            approach_scores=self.approach(features),
            width=self.max_width * torch.sigmoid(self.width(features).squeeze(-1)),
            score_logit=self.score(features).squeeze(-1),
            offset=offset,
        )
