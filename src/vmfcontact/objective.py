"""The total training objective of vMF-Contact (paper Sec. IV-B), configured by ``conf/loss/*.yaml``.

``L = w_width L_w + w_score L_c + w_baseline L_b + w_approach L_a + w_flow L_flow + w_rec L_rec``, with
the paper's weights ``(10, 0.1, 0.1, 0.1, 1e-4, 10)`` by default. The baseline loss ``L_b`` is one of
``cosine``, ``nll`` or ``bayes``. Width, baseline and approach terms are averaged over contacts matched
to a ground-truth grasp; the score term over all contacts (unmatched ones are negatives).

Schedule: before ``pretrain_steps`` the flow and the reconstruction are off; a Bayesian model trains its
likelihood with the NLL meanwhile (an untrained flow's evidence would make the posterior meaningless).
The flow's KL term sees detached features (``flow.detach_loss_input``): it learns the density of what the
encoder produces, while the Bayesian loss shapes the encoder through the evidence.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from torch import Tensor

from vmfcontact import losses
from vmfcontact.data.targets import GraspTargets, match_grasps, surface_patches
from vmfcontact.nn.model import GraspOutput

__all__ = ["GraspObjective", "LossWeights", "BASELINE_LOSSES"]

BASELINE_LOSSES = ("cosine", "nll", "bayes")
MEAN_LOSSES = ("cosine", "joint")


@dataclass
class LossWeights:
    """Weights of the loss terms (the paper's by default)."""

    width: float = 10.0
    score: float = 0.1
    baseline: float = 0.1
    approach: float = 0.1
    flow: float = 1e-4
    reconstruction: float = 10.0


@dataclass
class GraspObjective:
    """Computes targets and the weighted loss for a batch.

    baseline: ``cosine`` | ``nll`` | ``bayes``; entropy_weight: gamma of the Bayesian loss;
    match_radius: metres (paper: 0.02); match_max_angle_deg: normal consistency of a match (None: off, the
    paper; see ``data.targets.match_grasps`` and ``benchmarks/label_ceiling.py``); score_radius: metres, a
    contact is a positive for the grasp score only when its match is this close (None: every match);
    patch_radius / patch_points: the ground-truth patch for the
    reconstruction target; pretrain_steps: steps before the flow and reconstruction join.
    mean_loss (``nll`` and ``bayes`` only): ``cosine`` (default) trains the likelihood mean mu_c with the
    cosine loss and the concentration with the NLL / Bayesian loss of the detached mean
    (``checkpoint.build_model`` also gives the concentration head detached features, so the encoder learns
    exactly what the cosine model's does); ``joint`` is the paper: one loss for both. Jointly, the mean's
    gradient scales with kappa (which
    collapses on noisy targets) and the kappa gradient reshapes the mean's features: after 60 steps on 2 fixed
    scenes the joint NLL mean is at 1 - cos = 0.67, the decoupled one at 0.14, as the cosine model's.
    width_quantile: the width head learns this quantile of the matched widths (0.5: the median, L1, the
    paper; see :func:`vmfcontact.losses.width_loss`).
    """

    baseline: str = "bayes"
    weights: LossWeights = field(default_factory=LossWeights)
    entropy_weight: float = 1e-6
    match_radius: float = 0.01
    match_max_angle_deg: float | None = None
    score_radius: float | None = 0.005
    patch_radius: float = 0.02
    patch_points: int = 32
    pretrain_steps: int = 4000
    mean_loss: str = "cosine"
    width_quantile: float = 0.5

    def __post_init__(self) -> None:
        if self.baseline not in BASELINE_LOSSES:
            raise ValueError(f"loss baseline must be one of {BASELINE_LOSSES}, got {self.baseline!r}")
        if self.mean_loss not in MEAN_LOSSES:
            raise ValueError(f"loss mean_loss must be one of {MEAN_LOSSES}, got {self.mean_loss!r}")
        if not 0.0 < self.width_quantile < 1.0:
            raise ValueError(f"loss width_quantile must be in (0, 1), got {self.width_quantile}")
        if isinstance(self.weights, dict):
            self.weights = LossWeights(**self.weights)

    @property
    def uses_flow(self) -> bool:
        """Only the Bayesian loss uses (and so trains) the flow."""
        return self.baseline == "bayes"

    def flow_active(self, step: int) -> bool:
        return self.uses_flow and step >= self.pretrain_steps

    def reconstruction_active(self, step: int) -> bool:
        return step >= self.pretrain_steps

    def targets(self, out: GraspOutput, batch: dict[str, Tensor]) -> GraspTargets:
        return match_grasps(
            out.contacts.detach(),
            batch["grasp_contacts"],
            batch["grasp_baselines"],
            batch["grasp_approaches"],
            batch["grasp_widths"],
            batch["grasp_mask"],
            self.match_radius,
            inward=out.prior_direction.detach(),
            max_angle_deg=self.match_max_angle_deg,
        )

    def score_target(self, t: GraspTargets) -> Tensor:
        """Positives of the grasp score ``(B, M)`` bool: matched within ``score_radius`` (or matched at
        all)."""
        return t.matched if self.score_radius is None else t.matched & (t.distance <= self.score_radius)

    def __call__(
        self,
        out: GraspOutput,
        batch: dict[str, Tensor],
        step: int,
        flow_loss: Tensor | None = None,
        targets: GraspTargets | None = None,
    ) -> tuple[Tensor, dict[str, Tensor], GraspTargets]:
        """Total loss, its parts (unweighted, for logging) and the targets.

        flow_loss: the flow's KL term (``-mean log f(u)`` of detached features), when the flow is active.
        targets: :meth:`targets` of ``out`` and ``batch`` if already computed (they do not depend on the
        evidence).
        """
        t = self.targets(out, batch) if targets is None else targets
        w = t.matched.to(out.kappa.dtype)
        parts: dict[str, Tensor] = {
            "width": losses.width_loss(out.width, t.width, weight=w, quantile=self.width_quantile),
            "score": losses.score_loss(out.score_logit, self.score_target(t).to(out.score_logit.dtype)),
            "approach": losses.approach_bin_loss(
                out.approach_scores, t.approach, out.approach_bins.detach(), weight=w
            ),
        }
        decoupled = self.baseline != "cosine" and self.mean_loss == "cosine"
        mean = out.baseline.detach() if decoupled else out.baseline
        if self.baseline == "cosine":
            parts["baseline"] = losses.cosine_loss(out.baseline, t.baseline, weight=w)
        elif self.baseline == "nll" or not self.flow_active(step) or out.posterior_kappa is None:
            parts["baseline"] = losses.nll_loss(mean, out.kappa, t.baseline, weight=w)
        else:
            post_dir, post_kappa = (
                out.posterior(mean) if decoupled else (out.posterior_direction, out.posterior_kappa)
            )
            parts["baseline"] = losses.bayesian_loss(
                post_dir, post_kappa, out.kappa, t.baseline, self.entropy_weight, weight=w
            )
        if decoupled:
            parts["mean_cosine"] = losses.cosine_loss(out.baseline, t.baseline, weight=w)
        ws = self.weights
        total = (
            ws.width * parts["width"]
            + ws.score * parts["score"]
            + ws.approach * parts["approach"]
            + ws.baseline * (parts["baseline"] + parts.get("mean_cosine", 0.0))
        )
        if flow_loss is not None and self.flow_active(step):
            parts["flow"] = flow_loss
            total = total + ws.flow * flow_loss
        if out.patches is not None and self.reconstruction_active(step):
            gt, mask = surface_patches(
                out.contacts.detach(), batch["gt_points"], self.patch_points, self.patch_radius
            )
            b, m, p, _ = out.patches.shape
            cd = losses.chamfer_distance(
                out.patches.reshape(b * m, p, 3),
                gt.reshape(b * m, -1, 3),
                target_mask=mask.reshape(b * m, -1),
            )
            has = mask.reshape(b * m, -1).any(-1).to(cd.dtype)
            parts["reconstruction"] = (cd * has).sum() / has.sum().clamp_min(1.0)
            total = total + ws.reconstruction * parts["reconstruction"]
        parts["matched_fraction"] = w.mean().detach()
        return total, parts, t
