"""The vMF-Contact network: encoder -> heads -> flow evidence -> posterior -> optional FoldingNet patches."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from typing import Any

import torch
from torch import Tensor, nn

from vmfcontact.distributions import vmf
from vmfcontact.distributions.posterior import Posterior
from vmfcontact.grasp import approach_bins
from vmfcontact.nn.flow import DensityFlow
from vmfcontact.nn.folding import FoldingHead
from vmfcontact.nn.heads import ContactHeads
from vmfcontact.nn.precision import float32_region, to_float32
from vmfcontact.nn.stage_density import StageDensity
from vmfcontact.ops._checks import trusted_inputs

__all__ = ["VmfContact", "GraspOutput", "DIRECTION_EVIDENCE"]

DIRECTION_EVIDENCE = ("flow", "combined")
"""Which evidence updates the prior into the predicted baseline ``GraspOutput.direction`` of a model with a
stage density (``VmfContact.set_direction_evidence``; without one the two are the same):

* ``flow`` (default): the flow's own, the one the Bayesian loss trains the posterior with (a stage density
  returns it unchanged in training mode). The stage density, fitted afterwards or trained beside the flow,
  then lowers the certainty (``posterior_kappa``, what the rankings and OOD scores read) and leaves the
  direction as trained.
* ``combined``: the stage density's too: the full posterior's mean. Its lower evidence pulls some directions
  towards the prior, the negated normal: for the committed CPU model's stage-2 density, ~6% of the best
  contacts of fresh everyday views by more than 1 degree, up to 118. In clearing that cost 6.3 points of
  success on everyday piles (paired by round, p 0.01; ``results/cpu/README.md``, "Stop 41" and "Stop 42")."""


@dataclass
class GraspOutput(Posterior):
    """Everything the model predicts for a batch of B clouds with N' contact candidates each.

    Geometry (metres, world/camera frame of the input):
      contacts ``(B, N', 3)`` contact points (encoder samples plus the optional offset);
      index ``(B, N')`` int64 indices of the contact candidates in the input cloud;
      approach_bins ``(B, N', T, 3)`` the candidate approach directions of each baseline;
      approach ``(B, N', 3)`` the best-scoring bin's direction; width ``(B, N')``;
      patches ``(B, N', P, 3)`` reconstructed local surface (None without the FoldingNet head).
    Likelihood (aleatoric): baseline ``(B, N', 3)`` unit mean mu_c; kappa ``(B, N')`` its concentration.
    Evidence and posterior (None without a flow): log_evidence ``(B, N')`` log m_c; prior_direction
      ``(B, N', 3)`` = -normal at the contact, prior_kappa its concentration k0 (exact_posterior: which
      update); posterior_direction ``(B, N', 3)``; posterior_kappa ``(B, N')``.
      log_density ``(B, N')`` the flow's log-density of each contact's latent (its KL loss is ``-mean``);
      stage_log_density ``(B, N')`` the stage density's (with a ``stage_flow``; log_evidence then combines
      both); flow_log_evidence ``(B, N')`` the flow's own log m, the one the Bayesian loss trains on (equal
      to log_evidence without a stage density); flow_posterior_direction ``(B, N', 3)`` the posterior mean
      of that evidence (only where a stage density combined the two, in eval mode); direction_evidence:
      which of the two posteriors' means ``direction`` is (:data:`DIRECTION_EVIDENCE`).
    Scores: approach_scores ``(B, N', T)``; score_logit ``(B, N')`` (grasp success, pre-sigmoid).
    features ``(B, N', C)`` the contact features the heads saw.
    Certainty (``total_uncertainty``, ``certainty``, ``evidence``): the
    :class:`~vmfcontact.distributions.posterior.Posterior` properties.
    """

    contacts: Tensor
    index: Tensor
    baseline: Tensor
    kappa: Tensor
    approach_scores: Tensor
    approach_bins: Tensor
    approach: Tensor
    width: Tensor
    score_logit: Tensor
    features: Tensor
    prior_direction: Tensor
    prior_kappa: float = 1.0
    exact_posterior: bool = True
    log_evidence: Tensor | None = None
    log_density: Tensor | None = None
    stage_log_density: Tensor | None = None
    flow_log_evidence: Tensor | None = None
    posterior_direction: Tensor | None = None
    posterior_kappa: Tensor | None = None
    flow_posterior_direction: Tensor | None = None
    direction_evidence: str = "flow"
    patches: Tensor | None = None

    def float32(self) -> GraspOutput:
        """This output with its half-precision tensors (e.g. ``patches`` under autocast) as float32."""
        cast = {f.name: to_float32(v) for f in fields(self) if isinstance(v := getattr(self, f.name), Tensor)}
        return replace(self, **cast)

    @property
    def direction(self) -> Tensor:
        """The predicted baseline ``(B, N', 3)``: the posterior mean where there is a posterior, else mu_c;
        with a stage density, the posterior of ``direction_evidence``'s evidence (the flow's by default).

        With little evidence the posterior stays near the prior and the Bayesian loss moves mu_c only to
        rotate the posterior, so mu_c alone is not the Bayesian model's estimate.
        """
        if self.direction_evidence == "flow" and self.flow_posterior_direction is not None:
            return self.flow_posterior_direction
        return self.baseline if self.posterior_direction is None else self.posterior_direction

    def posterior(self, mean: Tensor, log_evidence: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """The posterior ``(direction (B, N', 3), kappa (B, N'))`` of the prior updated by ``log_evidence``
        ``(B, N')`` (None: this output's) along ``mean`` (e.g. the likelihood mean, or it detached). Needs a
        flow's evidence."""
        log_m = self.log_evidence if log_evidence is None else log_evidence
        if log_m is None:
            raise ValueError("no evidence: the model has no flow, or it was skipped")
        k0 = torch.full_like(log_m, self.prior_kappa)
        return vmf.posterior_update(self.prior_direction, k0, mean, log_m.exp(), exact=self.exact_posterior)

    @property
    def score(self) -> Tensor:
        """Grasp score in [0, 1], ``(B, N')``."""
        return torch.sigmoid(self.score_logit)


class VmfContact(nn.Module):
    """vMF-Contact: ``forward(xyz (B, N, 3), normals (B, N, 3)) -> GraspOutput``.

    Args:
        encoder: a point encoder returning ``EncoderOutput`` (``vmfcontact.nn.encoders``), with ``out_dim``.
        heads: the per-contact heads (their ``in_dim`` must equal the encoder's ``out_dim``).
        flow: the density flow giving evidence; None for models trained without it (cosine, NLL).
        stage_flow: a density of an encoder stage's features whose evidence joins the flow's (the less
            familiar of the two, in eval mode; :mod:`vmfcontact.nn.stage_density`); needs ``flow``.
        folding: the FoldingNet head; None without reconstruction.
        prior_concentration: k0 of the prior ``vMF(-n_c, k0)``.
        exact_posterior: conjugate update (default) or the paper's form.

    ``direction_evidence`` (:meth:`set_direction_evidence`, not part of the config): which evidence the
    predicted direction of a model with a stage density uses (:data:`DIRECTION_EVIDENCE`; ``flow``).
    """

    def __init__(
        self,
        encoder: nn.Module,
        heads: ContactHeads,
        flow: DensityFlow | None = None,
        folding: FoldingHead | None = None,
        prior_concentration: float = 1.0,
        exact_posterior: bool = True,
        stage_flow: StageDensity | None = None,
    ) -> None:
        super().__init__()
        if stage_flow is not None:
            if flow is None:
                raise ValueError("stage_flow needs a flow (its evidence is combined with the flow's)")
            dims = list(getattr(encoder, "level_dims", []))
            if stage_flow.stage >= len(dims):
                raise ValueError(
                    f"stage_flow: stage {stage_flow.stage} does not exist; the encoder's stages have "
                    f"{dims} channels"
                )
            stage_flow.build(dims[stage_flow.stage])
        self.encoder, self.heads, self.flow, self.folding = encoder, heads, flow, folding
        self.stage_flow = stage_flow
        self.prior_concentration = float(prior_concentration)
        self.exact_posterior = bool(exact_posterior)
        self.direction_evidence = "flow"

    def set_direction_evidence(self, value: str) -> None:
        """``flow`` or ``combined`` (:data:`DIRECTION_EVIDENCE`): the evidence whose posterior is
        ``GraspOutput.direction`` from now on, for a model with a stage density."""
        if value not in DIRECTION_EVIDENCE:
            raise ValueError(f"direction_evidence must be one of {DIRECTION_EVIDENCE}, got {value!r}")
        self.direction_evidence = value

    def forward(
        self,
        xyz: Tensor,
        normals: Tensor | Callable[[Tensor], Tensor],
        use_flow: bool = True,
        use_folding: bool = True,
        evidence_rows: Callable[[GraspOutput], Tensor] | None = None,
    ) -> GraspOutput:
        """xyz, normals ``(B, N, 3)`` (metres; unit normals towards the camera) -> :class:`GraspOutput`.

        Only the contact candidates' normals are used: ``normals`` may also be a function of their indices
        ``(B, N')`` into xyz returning their normals ``(B, N', 3)`` (e.g. estimated there only).
        ``use_flow`` / ``use_folding`` skip those parts (e.g. while pre-training); their fields are then None.
        ``evidence_rows``: a function of the output before its evidence, returning the ``(B, N')`` bool mask
        of the contacts whose evidence is needed (training: the matched ones). The flow then runs on those
        only (``DensityFlow.log_prob``'s ``rows``): ``log_density`` is NaN elsewhere, and ``log_evidence``
        there is the clamp's lower end, so the posterior is the prior. Not with a ``stage_flow``.
        """
        given = not callable(normals)
        if xyz.ndim != 3 or xyz.shape[-1] != 3 or (given and normals.shape != xyz.shape):
            shape = tuple(normals.shape) if given else "a function"
            raise ValueError(f"xyz and normals must both be (B, N, 3), got {tuple(xyz.shape)} and {shape}")
        enc = self.encoder(xyz)  # may run in half precision under autocast
        # heads (vMF concentration), flow and posterior in float32 (see vmfcontact.nn.precision)
        with float32_region(xyz), trusted_inputs():  # the vMF checks: on values computed here, not the user's
            out = self._heads_and_evidence(xyz, normals, enc, use_flow, evidence_rows)
        if self.folding is not None and use_folding:
            out.patches = self.folding(out.features, out.contacts)
        return out

    def _heads_and_evidence(
        self,
        xyz: Tensor,
        normals: Tensor | Callable[[Tensor], Tensor],
        enc: Any,
        use_flow: bool,
        evidence_rows: Callable[[GraspOutput], Tensor] | None = None,
    ) -> GraspOutput:
        given = not callable(normals)
        feats = to_float32(enc.features)
        if given:
            at_contacts = to_float32(torch.gather(normals, 1, enc.index.unsqueeze(-1).expand(-1, -1, 3)))
        else:
            at_contacts = normals(enc.index).to(xyz)
        prior_dir = -torch.nn.functional.normalize(at_contacts, dim=-1, eps=1e-6)
        h = self.heads(feats, prior_dir)
        contacts = enc.xyz if h.offset is None else enc.xyz + h.offset
        bins = approach_bins(h.mean, self.heads.num_bins)
        best = h.approach_scores.argmax(-1)
        approach = torch.gather(bins, 2, best[..., None, None].expand(-1, -1, 1, 3)).squeeze(2)
        out = GraspOutput(
            contacts=to_float32(contacts),
            index=enc.index,
            baseline=h.mean,
            kappa=h.kappa,
            approach_scores=h.approach_scores,
            approach_bins=bins,
            approach=approach,
            width=h.width,
            score_logit=h.score_logit,
            features=feats,
            prior_direction=prior_dir,
            prior_kappa=self.prior_concentration,
            exact_posterior=self.exact_posterior,
        )
        if self.flow is not None and use_flow:
            if evidence_rows is None:
                out.log_density = self.flow.log_prob(feats)
                out.log_evidence = self.flow.evidence_from_log_prob(out.log_density)
            else:
                if self.stage_flow is not None:
                    raise ValueError("evidence_rows: the stage density needs every contact's evidence")
                rows = evidence_rows(out)
                out.log_density = self.flow.log_prob(feats, rows)
                log_m = self.flow.evidence_from_log_prob(out.log_density)
                out.log_evidence = torch.where(rows, log_m, self.flow.log_evidence_range[0])
            out.flow_log_evidence = out.log_evidence
            if self.stage_flow is not None:  # the less familiar layer decides (eval mode)
                out.stage_log_density = self.stage_flow.log_prob(enc.levels, out.contacts)
                out.log_evidence = self.stage_flow.combine(
                    out.log_evidence, out.stage_log_density, *self.flow.log_evidence_range
                )
            out.posterior_direction, out.posterior_kappa = out.posterior(h.mean)
            if out.log_evidence is not out.flow_log_evidence:  # eval mode: the stage density lowered it
                out.flow_posterior_direction = out.posterior(h.mean, out.flow_log_evidence)[0]
        out.direction_evidence = self.direction_evidence
        return out

    def parameter_groups(self) -> dict[str, list[nn.Parameter]]:
        """Parameters by role: ``backbone`` (encoder, attention, heads), ``flow``, ``reconstruction``."""
        groups = {
            "backbone": list(self.encoder.parameters()) + list(self.heads.parameters()),
            "flow": []
            if self.flow is None
            else list(self.flow.parameters())
            + ([] if self.stage_flow is None else list(self.stage_flow.parameters())),
            "reconstruction": [] if self.folding is None else list(self.folding.parameters()),
        }
        return groups
