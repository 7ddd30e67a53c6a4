"""Evidence from a second layer: a density of an encoder stage's features, combined with the flow's evidence.

The contact features the heads and the flow see are shaped by the grasp losses, and keep only part of what
makes an object unfamiliar. Measured on the ``experiment=cpu_paper`` model (per-scene OOD AUROC,
``benchmarks/uncertainty_ceiling.py``): the flow's evidence on the contact features flags smooth procedural
blobs (0.92) and misses the EGAD meshes (0.62), while a density of the encoder's third stage (128 channels,
before the decoder) flags EGAD (0.88) and calls the blobs *more* familiar than held-out scenes. No layer flags
both; the less familiar of the two does.

Measured since (``results/cpu/README.md``, "Stop 23"): on two trained ``experiment=cpu_paper`` runs it did not
help. On one, whose flow already separated both sets, it lowered blobs 0.90 -> 0.86. On the other (a post-hoc
fit) it lowered blobs 0.83 -> 0.54 and raised only one of two EGAD sets (0.57 -> 0.71). It is an option
(``stage_flow=stage2``, off by default) to build on, not a recommendation.
Stop 31: fitted afterwards (:mod:`vmfcontact.fit_density`) to the default ``experiment=cpu`` model, whose
own flow flags neither set (0.41-0.51), it flags both EGAD sets (0.83-0.90 over two fit seeds) and leaves the
blobs at chance: there the minimum costs nothing.

:class:`StageDensity` models the features of stage ``stage`` (``EncoderOutput.levels``), taken at each
contact's nearest point of that stage, with its own flow (:class:`~vmfcontact.nn.flow.DensityFlow`, input
detached: the encoder is not trained through it), and maps its log-density onto the scale of the flow's
``log m`` by matching running means and standard deviations over the training contacts::

    log m_stage = mean(log m) + (log f_stage - mean(log f_stage)) * std(log m) / std(log f_stage)
    log m       = min(log m_flow, log m_stage) + offset   (eval mode; offset: the certainty budget)

so a contact is as familiar as its least familiar layer. In training mode the statistics are updated and the
flow's own ``log m`` is returned unchanged: the Bayesian loss trains on the flow's evidence as the paper
does, and the stage's flow is trained by its negative log-likelihood alone.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from vmfcontact.nn.flow import DensityFlow, running_update_
from vmfcontact.ops import gather_points, knn

__all__ = ["StageDensity", "COMBINES"]

COMBINES = ("min", "mean")


class StageDensity(nn.Module):
    """A density of encoder stage ``stage`` (``in_dim`` channels) at the contacts, as evidence.

    Args:
        stage: the index into ``EncoderOutput.levels`` (0: the contact level before the decoder).
        in_dim: that stage's channel count; None: the encoder's (:class:`VmfContact` calls :meth:`build`
            with its ``level_dims``, and checks a given one).
        latent_dim, num_blocks, hidden_dim, n_modes, family, normalization, latent_noise: the flow
            (:class:`DensityFlow`'s arguments).
        combine: how eval mode joins the two evidences: ``min`` (the less familiar layer decides) or
            ``mean`` (the mean of the two z-scores on the flow's scale, ``mean(log m) + (d_flow + d_stage) /
            sqrt(2)`` with ``d`` each layer's offset from ``mean(log m)``: a contact unfamiliar to one layer
            only is flagged half as strongly, and each layer's noise counts half).
        evidence_offset: nats added to the combined ``log m`` in eval mode (a certainty budget, set after the
            fit by :func:`vmfcontact.fit_density.evidence_offset`: where the evidence sits against the
            likelihood's concentration decides how much the total uncertainty and the posterior heed it).
    """

    def __init__(
        self,
        stage: int = 2,
        in_dim: int | None = None,
        latent_dim: int | None = 16,
        num_blocks: int = 4,
        hidden_dim: int = 64,
        n_modes: int = 20,
        family: str = "autoregressive",
        normalization: str = "batch",
        latent_noise: float = 0.0,
        combine: str = "min",
        evidence_offset: float = 0.0,
    ) -> None:
        super().__init__()
        if isinstance(stage, bool) or not isinstance(stage, int) or stage < 0:
            raise ValueError(f"stage must be an integer >= 0, got {stage!r}")
        if combine not in COMBINES:
            raise ValueError(f"combine must be one of {list(COMBINES)}, got {combine!r}")
        self.stage = stage
        self.combine_rule = combine
        self.evidence_offset = float(evidence_offset)
        self._flow_args = dict(
            latent_dim=latent_dim,
            num_blocks=num_blocks,
            hidden_dim=hidden_dim,
            n_modes=n_modes,
            family=family,
            normalization=normalization,
            latent_noise=latent_noise,
        )
        self.flow: DensityFlow | None = None
        if in_dim is not None:
            self.build(in_dim)
        # running mean and variance over training contacts of (the flow's log m, this stage's log-density);
        # NaN until the first training batch (no combination before)
        self.register_buffer("stats", torch.full((4,), float("nan")))

    def build(self, in_dim: int) -> None:
        """Build the flow for ``in_dim`` channels (once; again with another ``in_dim`` is an error)."""
        if self.flow is not None:
            if self.flow.in_dim != in_dim:
                raise ValueError(
                    f"stage_flow: stage {self.stage} has {in_dim} channels, the flow was built for "
                    f"{self.flow.in_dim} (in_dim)"
                )
            return
        self.flow = DensityFlow(in_dim=in_dim, detach_input=True, evidence_gradient=False, **self._flow_args)

    def features(self, levels: list[tuple[Tensor, Tensor]], contacts: Tensor) -> Tensor:
        """The stage's features ``(B, N', C)`` at each contact's nearest stage point; contacts ``(B, N', 3)``
        metres."""
        if self.stage >= len(levels):
            raise ValueError(f"stage {self.stage} does not exist: the encoder has {len(levels)} levels")
        xyz, feats = levels[self.stage]
        _, nearest = knn(xyz.float(), contacts.float(), 1)
        return gather_points(feats.float(), nearest[..., 0])

    def log_prob(self, levels: list[tuple[Tensor, Tensor]], contacts: Tensor) -> Tensor:
        """The stage's log-density ``(B, N')`` (nats) at the contacts."""
        return self.flow.log_prob(self.features(levels, contacts))

    def combine(self, log_evidence: Tensor, log_prob: Tensor, lo: float, hi: float) -> Tensor:
        """``log m`` ``(B, N')`` from the flow's ``log_evidence`` and this stage's ``log_prob``.

        Training mode: the statistics are updated and ``log_evidence`` is returned. Eval mode: the minimum of
        the two (module docstring; or their mean, ``combine``), the mapped stage evidence clamped to ``[lo,
        hi]``, plus ``evidence_offset``, clamped again."""
        if self.training:
            self._update(log_evidence.detach().float(), log_prob.detach().float())
            return log_evidence
        mean_m, var_m, mean_s, var_s = self.stats.unbind()
        mapped = mean_m + (log_prob - mean_s) * (var_m / var_s.clamp(min=1e-12)).sqrt()
        mapped = mapped.clamp(lo, hi)
        if self.combine_rule == "min":
            combined = torch.minimum(log_evidence, mapped)
        else:  # the mean of the two z-scores, back on the flow's scale
            combined = mean_m + (log_evidence - mean_m + mapped - mean_m) / 2**0.5
        combined = (combined + self.evidence_offset).clamp(lo, hi)
        return torch.where(self.stats.isnan().any(), log_evidence, combined)  # never trained: the flow's

    def _update(self, log_m: Tensor, log_p: Tensor) -> None:
        ok = log_m.isfinite() & log_p.isfinite()
        n = ok.sum().clamp(min=1)
        batch = []
        for v in (log_m, log_p):
            mean = torch.where(ok, v, 0.0).sum() / n
            batch += [mean, torch.where(ok, (v - mean) ** 2, 0.0).sum() / n]
        running_update_(self.stats, torch.stack(batch), ok.any())
