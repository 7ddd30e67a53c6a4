"""Feature density -> evidence: a normflows flow on a trainable Gaussian-mixture base, with a chosen
estimator.

Evaluating a flow's log-density is the hidden cost of "uncertainty in one forward pass". normflows' residual
flow, in eval mode, sums at least 21 power-series terms of its log-det with a fresh random probe on every
call: seconds per cloud at the paper's 240-d features, and two calls disagree. This
module therefore makes the estimator an explicit, configured choice (``conf/flow/<option>.yaml``):

* ``family="residual"`` (normflows ``Residual(LipschitzMLP)`` blocks, each followed by an
  ``AffineConstFlow``). Training always uses normflows' unbiased stochastic log-det (Neumann-series
  gradients). Evaluation uses ``estimator``:

  - ``"exact"``: the block Jacobian from ``H`` vector-Jacobian products (VJPs), then ``slogdet``. Exact and
    deterministic; cheap on a small latent, ``H`` VJPs per block at full dimension.
  - ``"truncated"``: ``log det(I + J) ~ sum_{k<=K} (-1)^{k+1} tr(J^k) / k`` with ``K = eval_terms`` and each
    trace from fixed probe vectors ``v_p`` (seeded Rademacher, the same for every point and every call, so a
    point's evidence depends on that point alone); ``eval_probes`` of them cost ``K`` VJPs each. With
    ``eval_probes=None`` (or >= H) the probes are the basis vectors and the traces are exact.

* ``family="coupling"`` (RealNVP: normflows ``MaskedAffineFlow`` with alternating masks and tanh-bounded
  log-scales), ``"autoregressive"`` (MAF: ``MaskedAffineAutoregressive`` + ``Permute``, evaluated in MADE's
  one-pass direction), ``"radial"`` (``Radial``). Their log-det is exact and closed-form, the same in
  training and eval.

Every family models ``latent_dim`` features: the contact features are projected by a matrix with orthonormal
rows (NatPN; a learned subspace; orthonormality stops the projection collapsing the latent onto a line,
where every input, out-of-distribution ones included, would get the same high density), then
batch-normalised without affine parameters (``normalization="batch"``) or whitened (``"whiten"``: identity
covariance in every direction, so a collapse of the features onto a subspace cannot raise their density).
``latent_dim=None`` models the features themselves (the paper).
All families evaluate deterministically in eval mode. ``benchmarks/evidence.py`` measures cost and quality.

Evidence: ``log m = clamp(log N_H + log f(u))`` with a clamp that keeps the gradient (straight-through),
and NatPN's budgets for ``log N_H``: ``constant`` (0), ``half_dim`` (H/2), ``dim`` (H), ``normal``
(``0.5 log(4 pi) H``), H the latent dimension; or ``centered``: ``log N_H = target_log_evidence - r``, r a
running mean of the training contacts' ``log f(u)`` (a buffer, updated in training mode like batch norm's), so
that a typical training contact gets ``log m = target_log_evidence`` whatever the latent's dimension.

Why ``centered``: the posterior over the mean direction has concentration ~ k0 + m. With NatPN's budgets at
the 48-d or 240-d features a training contact gets log m ~ 30 (m ~ 1e13): the posterior is the likelihood,
the total uncertainty equals the aleatoric one, and the Bayesian loss's gradient into the evidence
(~ kappa A3'(k') ~ kappa / k'^2) vanishes, so the evidence cannot learn where the prediction fails.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import normflows as nf
import torch
from torch import Tensor, nn
from torch.nn.utils.parametrizations import orthogonal

__all__ = [
    "BUDGETS",
    "MAX_LOG_EVIDENCE",
    "ESTIMATORS",
    "NORMALIZATIONS",
    "Whitening",
    "FAMILIES",
    "DensityFlow",
    "probe_vectors",
    "residual_log_det_exact",
    "residual_log_det_series",
    "straight_through_clamp",
]

BUDGETS = {
    "constant": lambda h: 0.0,
    "half_dim": lambda h: 0.5 * h,
    "dim": lambda h: float(h),
    "normal": lambda h: 0.5 * math.log(4 * math.pi) * h,
    # plus target_log_evidence minus a running mean of log f (see the module docstring)
    "centered": lambda h: 0.0,
}
# upper end of the log-evidence clamp (nats): the exact posterior update squares k0 mu0 + m mu in float32,
# which overflows for m above ~e^44 (e^88 ~ float32's largest value)
MAX_LOG_EVIDENCE = 44.0
CENTER_MOMENTUM = 0.01  # weight of each training batch in the running mean of the ``centered`` budget
ESTIMATORS = ("exact", "truncated")  # eval-mode log-det of the residual family
# |log-scale| bound of each coupling layer (tanh): densities stay finite far from the data
COUPLING_LOG_SCALE_BOUND = 3.0


def straight_through_clamp(x: Tensor, lo: float, hi: float) -> Tensor:
    """``clamp(x, lo, hi)`` in the forward pass, identity gradient in the backward pass.

    Written as ``clamp(x) + (x - x.detach())`` (the second term is exactly 0), not ``x + (clamp(x) - x)``,
    which loses the clamped value to rounding when |x| is huge (e.g. -1e10 + 1e10 - 30 = 0 in float32).
    """
    return x.detach().clamp(lo, hi) + (x - x.detach())


# ----------------------------------------------------------------------------------------------- families
# Each builder returns the flow layers of ``nf.NormalizingFlow`` (base -> data order) for a d-dim latent.
# normflows' ``log_prob`` runs them backwards through ``inverse``: the density direction.


def _residual_layers(d: int, hidden: int, num_blocks: int, lipschitz_const: float) -> list[nf.flows.Flow]:
    layers: list[nf.flows.Flow] = []
    for _ in range(num_blocks):
        net = nf.nets.LipschitzMLP([d, hidden, hidden, d], init_zeros=True, lipschitz_const=lipschitz_const)
        # reduce_memory=False: normflows' memory-saving estimator (gradient in the forward pass) scales every
        # row's log-det gradient by the upstream gradient of row 0, right only for a loss that weights all
        # rows alike (a mean NLL). The evidence enters the Bayesian loss with per-contact weights (0 for
        # unmatched contacts), so it would get row 0's weight on the sum over all rows
        # (tests/test_flow.py::test_residual_training_gradients_are_per_row)
        block = nf.flows.Residual(net, reduce_memory=False)
        # the power-series distribution's parameters are read with .item(): constants, not weights
        block.iresblock.geom_p.requires_grad_(False)
        block.iresblock.lamb.requires_grad_(False)
        # a trainable affine starting at the identity: the latent is already batch-normalised, and
        # ActNorm's data-dependent init would fire on whatever batch comes first (even in eval mode)
        layers += [block, nf.flows.AffineConstFlow((d,))]
    return layers


def _coupling_layers(d: int, hidden: int, num_blocks: int, lipschitz_const: float) -> list[nf.flows.Flow]:
    bound = COUPLING_LOG_SCALE_BOUND
    mask = (torch.arange(d) % 2).float()
    layers: list[nf.flows.Flow] = []
    for i in range(num_blocks):
        m = mask if i % 2 == 0 else 1 - mask  # alternate which half is transformed
        # log-scale net: bound * tanh(a / bound), the identity near 0
        s = nf.nets.MLP(
            [d, hidden, hidden, d],
            init_zeros=True,
            output_fn="tanh",
            score_scale=1 / bound,
            output_scale=bound,
        )
        t = nf.nets.MLP([d, hidden, hidden, d], init_zeros=True)
        layers.append(nf.flows.MaskedAffineFlow(m, t, s))
    return layers


def _autoregressive_layers(
    d: int, hidden: int, num_blocks: int, lipschitz_const: float
) -> list[nf.flows.Flow]:
    layers: list[nf.flows.Flow] = []
    for i in range(num_blocks):
        # normflows' MAF is one MADE pass in ``forward`` and d passes in ``inverse``; ``Reverse`` puts the
        # one-pass direction on the density side (sampling, which we never do, becomes the slow one)
        layers.append(nf.flows.Reverse(nf.flows.MaskedAffineAutoregressive(d, hidden, num_blocks=2)))
        if i < num_blocks - 1:
            layers.append(nf.flows.Permute(d, mode="swap"))  # vary the autoregressive order
    return layers


def _radial_layers(d: int, hidden: int, num_blocks: int, lipschitz_const: float) -> list[nf.flows.Flow]:
    # normflows' Radial only has the map and its log-det in ``forward``;
    # ``Reverse`` makes that the density side
    return [nf.flows.Reverse(nf.flows.Radial((d,))) for _ in range(num_blocks)]


FAMILIES: dict[str, Callable[[int, int, int, float], list[nf.flows.Flow]]] = {
    "residual": _residual_layers,
    "coupling": _coupling_layers,
    "autoregressive": _autoregressive_layers,
    "radial": _radial_layers,
}


def probe_vectors(d: int, num: int | None, seed: int) -> Tensor:
    """Fixed trace probes ``(P, d)`` with ``sum_p v_p v_p^T = I`` exactly (basis) or in expectation
    (Rademacher / sqrt(P)).
    """
    if num is None or num >= d:
        return torch.eye(d)
    g = torch.Generator().manual_seed(seed)
    signs = torch.randint(0, 2, (num, d), generator=g).float() * 2 - 1
    return signs / math.sqrt(num)


# how DensityFlow normalises its latent (see its docstring)
NORMALIZATIONS = ("batch", "whiten")


class Whitening(nn.Module):
    """Batch whitening of ``(M, H)`` rows: ``u = L^-1 (x - mean)``, ``L L^T = cov + eps * (tr(cov) / H) I``
    (Cholesky), so the rows of a training batch have identity covariance in every direction, not only per
    coordinate as with batch norm. Training mode: the batch's mean and covariance (the gradient flows through
    them, as batch norm's does) and running estimates ``running <- running + momentum (batch - running)``;
    eval mode: the running ones. ``momentum=0`` leaves the running estimates alone.

    Why: an input that shrinks in some direction (features collapsing onto a subspace, e.g. under a gradient
    that rewards density) stays at unit variance after whitening, so a density of ``u`` gains nothing from the
    collapse and its gradient does not reward it. Directions below ``eps`` of the mean variance (an exact null
    direction, e.g. of a LayerNorm output) are not rescaled; ``DensityFlow(latent_noise=...)`` bounds those.
    """

    def __init__(self, dim: int, eps: float = 1e-5, momentum: float = 0.1) -> None:
        super().__init__()
        if dim < 1 or not eps > 0.0 or not 0.0 <= momentum <= 1.0:
            raise ValueError(f"need dim >= 1, eps > 0, 0 <= momentum <= 1; got {dim}, {eps}, {momentum}")
        self.dim, self.eps, self.momentum = int(dim), float(eps), float(momentum)
        self.register_buffer("running_mean", torch.zeros(dim))
        self.register_buffer("running_cov", torch.eye(dim))

    @staticmethod
    def _factor(cov: Tensor, eps: float) -> Tensor:
        """Lower Cholesky factor of ``cov + eps * (tr(cov) / H) I`` ``(H, H)`` (``cholesky_ex``: no host sync
        for its error check; the ridge keeps the matrix positive definite)."""
        d = cov.shape[-1]
        eye = torch.eye(d, dtype=cov.dtype, device=cov.device)
        return torch.linalg.cholesky_ex(cov + (eps * cov.diagonal().mean().clamp(min=1e-12)) * eye).L

    def forward(self, x: Tensor) -> Tensor:
        if x.dim() != 2 or x.shape[1] != self.dim:
            raise ValueError(f"Whitening expects (M, {self.dim}) rows, got {tuple(x.shape)}")
        if self.training:
            if len(x) < 2:
                raise ValueError(f"Whitening needs at least 2 rows in training mode, got {len(x)}")
            mean = x.mean(0)
            xc = x - mean
            cov = xc.T @ xc / len(x)
            if self.momentum > 0.0:
                with torch.no_grad():
                    n = len(x)
                    self.running_mean.lerp_(mean.detach().to(self.running_mean.dtype), self.momentum)
                    unbiased = cov.detach().to(self.running_cov.dtype) * (n / (n - 1))
                    self.running_cov.lerp_(unbiased, self.momentum)
        else:
            mean, cov = self.running_mean.to(x.dtype), self.running_cov.to(x.dtype)
            xc = x - mean
        chol = self._factor(cov, self.eps)
        return torch.linalg.solve_triangular(chol, xc.T, upper=False).T


class DensityFlow(nn.Module):
    """Density of contact features and the evidence it implies.

    Args:
        in_dim: feature size C of the contact features ``(..., C)``.
        latent_dim: size H of the projected latent the flow models; ``None`` models the features
            themselves (the paper's setting; use ``estimator="truncated"`` there, see the module docstring).
        num_blocks: flow layers (residual: blocks, each followed by an elementwise affine).
        hidden_dim: width of each layer's networks (two hidden layers; unused by ``radial``).
        n_modes: components of the trainable Gaussian-mixture base (20 in the paper).
        lipschitz_const: Lipschitz bound of each residual block's MLP (< 1 keeps it invertible).
        budget: certainty budget ``log N_H``, one of :data:`BUDGETS`.
        target_log_evidence: ``budget="centered"`` only: log m of a typical training contact (nats).
        log_evidence_range: clamp ``(lo, hi)`` of ``log m`` (straight-through), ``lo < hi <=``
            :data:`MAX_LOG_EVIDENCE` (the exact posterior update squares ``k0 mu0 + m mu`` in float32).
        detach_input: the flow sees detached features, so neither its density loss nor the evidence reshapes
            the encoder (the encoder is trained by the prediction losses; the flow models what it produces).
        latent_noise: standard deviation σ of isotropic Gaussian noise added to the normalised latent in
            training mode (every pass: evidence and density fit), none in eval mode. The encoder's features
            are rank-deficient (their covariance has an exact null direction and most of its variance in a
            few directions), and the likelihood of a flow on such data has no maximum: it grows without
            bound as the flow contracts the thin directions, and the gradient it sends those features grows
            as 1 / (their spread)^2. On ``u + σ ε`` every density is at most ``(2 π σ^2)^(-H/2)``, so the
            fit is well posed (a smoothed density; a flow that fits it is smooth at the scale σ).
            The bound is loose where H is large: collapsing a unit-variance direction onto the noise raises
            the mean log-density by at most ``0.5 log((1 + σ^2) / σ^2)`` nats, so at H = 48 a complete
            collapse gains up to 60 nats at σ = 0.3 (past a 40-nat evidence clamp) and 32 at σ = 0.6.
            ``0``: no noise.
        normalization: how the (projected) latent is normalised, one of :data:`NORMALIZATIONS`:
            ``"batch"``: per-coordinate batch norm without affine parameters (NatPN); ``"whiten"``: batch
            whitening (:class:`Whitening`, identity covariance in every direction), so that features
            collapsing onto a subspace do not raise the density (with ``latent_noise`` for the exact null
            directions it cannot rescale).
        input_gradient_scale: with ``detach_input=False``, the factor on the gradient reaching the features
            from the flow (the evidence's push on the encoder), in ``(0, 1]``; the values are unchanged.
        detach_loss_input: with ``detach_input=False``, still fit the density (:meth:`density_loss`) to
            detached features, so that only the evidence's gradient reshapes the encoder. A density loss
            that reaches the encoder rewards it for packing its features into a smaller volume, whatever
            that does to the predictions. ``False``: one pass serves both (``experiment=cpu_paper``'s runs
            in ``results/cpu/`` before it fitted detached features). With the fit a pass of its own
            (:attr:`fits_separately`), a training step runs the first pass at the matched contacts only,
            the ones whose evidence enters the Bayesian loss (``VmfContactModule.evidence_on_matched``).
        loss_subset: rows (contacts) of that detached fit per training step, drawn at random from the
            batch's ``B * N'`` after the batch normalisation (an unbiased estimate of the same mean, at a
            fraction of the second pass's cost); ``None``: every row.
        evidence_gradient: let the Bayesian loss's gradient reach the flow through the evidence (NatPN).
            Off by default: the flow is then a pure density estimator trained by its KL term. With it on,
            the Bayesian gradient outweighs the KL term (weight 1e-4) on the flow's parameters. Measured with
            the current labels (``experiment=cpu_paper`` at 2000 steps, with ``detach_input=False``): its
            evidence flags procedural blobs per scene (AUROC 0.90 with the clamp at 40 nats, against 0.48
            for the default; at 30 most test contacts were clamped and tied). With the earlier, broken labels
            it had ranked OOD objects *above* training objects.
        evidence_log_det_gradient: with ``evidence_gradient``, whether the residual blocks' log-dets carry
            the evidence's gradient. ``False``: they still enter its value (training: normflows' unbiased
            estimator, no graph), but the evidence trains the flow and the encoder through the base density
            at the flow's output (and the affine layers) only; the volume the residual blocks give each
            region is fitted by :meth:`density_loss` alone, over every contact, not only the matched ones
            whose evidence the Bayesian loss rewards. Needs the density fit as a pass of its own
            (``detach_loss_input=True``, ``detach_input=False``) and ``family="residual"``.
        family: the flow layers, one of :data:`FAMILIES`.
        estimator: the residual family's eval-mode log-det, one of :data:`ESTIMATORS` (other families:
            ``"exact"``).
        eval_terms: power-series terms K of ``estimator="truncated"``.
        eval_probes: fixed probe vectors of ``estimator="truncated"``; ``None``: exact traces (H probes).
        probe_seed: seed of those probes (they are rebuilt from it, not stored in checkpoints).
    """

    def __init__(
        self,
        in_dim: int = 240,
        latent_dim: int | None = 16,
        num_blocks: int = 4,
        hidden_dim: int = 64,
        n_modes: int = 20,
        lipschitz_const: float = 0.97,
        budget: str = "normal",
        target_log_evidence: float = 3.0,
        log_evidence_range: tuple[float, float] = (-30.0, 30.0),
        detach_input: bool = True,
        input_gradient_scale: float = 1.0,
        latent_noise: float = 0.0,
        normalization: str = "batch",
        evidence_gradient: bool = False,
        evidence_log_det_gradient: bool = True,
        detach_loss_input: bool = True,
        loss_subset: int | None = None,
        family: str = "residual",
        estimator: str = "exact",
        eval_terms: int = 4,
        eval_probes: int | None = 1,
        probe_seed: int = 0,
    ) -> None:
        super().__init__()
        if budget not in BUDGETS:
            raise ValueError(f"budget must be one of {sorted(BUDGETS)}, got {budget!r}")
        if family not in FAMILIES:
            raise ValueError(f"family must be one of {sorted(FAMILIES)}, got {family!r}")
        if normalization not in NORMALIZATIONS:
            raise ValueError(f"normalization must be one of {list(NORMALIZATIONS)}, got {normalization!r}")
        if estimator not in ESTIMATORS:
            raise ValueError(f"estimator must be one of {list(ESTIMATORS)}, got {estimator!r}")
        if family != "residual" and estimator != "exact":
            raise ValueError(
                f"estimator={estimator!r} applies to family='residual' only ({family!r} has an exact log-det)"
            )
        if int(eval_terms) < 1 or (eval_probes is not None and int(eval_probes) < 1):
            raise ValueError(
                f"eval_terms and eval_probes must be >= 1 (eval_probes may be None), "
                f"got {eval_terms}, {eval_probes}"
            )
        if latent_dim and latent_dim > in_dim:
            raise ValueError(f"latent_dim ({latent_dim}) must not exceed in_dim ({in_dim})")
        self.in_dim = in_dim
        self.latent_dim = latent_dim or in_dim
        self.detach_input = bool(detach_input)
        if not 0.0 < float(input_gradient_scale) <= 1.0:
            raise ValueError(f"input_gradient_scale must be in (0, 1], got {input_gradient_scale}")
        self.input_gradient_scale = float(input_gradient_scale)
        if not float(latent_noise) >= 0.0:
            raise ValueError(f"latent_noise must be >= 0 (a standard deviation), got {latent_noise}")
        self.latent_noise = float(latent_noise)
        self.detach_loss_input = bool(detach_loss_input)
        if loss_subset is not None and int(loss_subset) < 1:
            raise ValueError(f"loss_subset must be >= 1 rows or None, got {loss_subset}")
        self.loss_subset = None if loss_subset is None else int(loss_subset)
        self.evidence_gradient = bool(evidence_gradient)
        self.evidence_log_det_gradient = bool(evidence_log_det_gradient)
        if not self.evidence_log_det_gradient and (
            family != "residual" or detach_input or not detach_loss_input
        ):
            raise ValueError(
                "evidence_log_det_gradient=False needs family='residual' and the density fit as a pass of"
                f" its own (detach_loss_input=True, detach_input=False); got family={family!r}, "
                f"detach_input={detach_input}, detach_loss_input={detach_loss_input}"
            )
        self.family, self.estimator, self.eval_terms = family, estimator, int(eval_terms)
        self.proj = (
            orthogonal(nn.Linear(in_dim, self.latent_dim, bias=False)) if latent_dim else nn.Identity()
        )
        self.normalization = normalization
        self.norm = (
            nn.BatchNorm1d(self.latent_dim, affine=False)
            if normalization == "batch"
            else Whitening(self.latent_dim)
        )
        d = self.latent_dim
        layers = FAMILIES[family](d, hidden_dim, num_blocks, lipschitz_const)
        base = nf.distributions.GaussianMixture(n_modes, d, trainable=True)
        self.flow = nf.NormalizingFlow(base, layers).float()  # normflows' GMM parameters are float64
        # not persistent: rebuilt from probe_seed, so checkpoints of every estimator share their keys
        self.register_buffer("probes", probe_vectors(d, eval_probes, probe_seed), persistent=False)
        self.budget = budget
        self.log_budget = BUDGETS[budget](d)
        self.target_log_evidence = float(target_log_evidence)
        # running mean of the training log-density (budget="centered"); NaN until the first training batch.
        # Stored in checkpoints only for that budget (checkpoints of the other budgets keep their keys).
        self.register_buffer("log_prob_center", torch.tensor(float("nan")), persistent=budget == "centered")
        self.set_log_evidence_range(*log_evidence_range)

    def set_log_evidence_range(self, lo: float, hi: float) -> None:
        """Clamp ``log m`` to ``[lo, hi]`` nats from now on (e.g. to evaluate a checkpoint with another
        clamp)."""
        lo, hi = float(lo), float(hi)
        if not lo < hi <= MAX_LOG_EVIDENCE:
            raise ValueError(
                f"log_evidence_range must satisfy lo < hi <= {MAX_LOG_EVIDENCE} nats (the exact posterior "
                f"update overflows float32 above), got ({lo}, {hi})"
            )
        self.log_evidence_range = (lo, hi)

    def latent(self, features: Tensor) -> Tensor:
        """Projected, normalised latent ``(M, H)`` of features ``(M, C)``; plus ``latent_noise`` in training
        mode."""
        if self.detach_input:
            features = features.detach()
        elif self.input_gradient_scale != 1.0:  # the same values, a scaled gradient
            features = features.detach() + self.input_gradient_scale * (features - features.detach())
        u = self.norm(self.proj(features))
        if self.training and self.latent_noise > 0.0:
            u = u + self.latent_noise * torch.randn_like(u)
        return u

    def log_prob(self, features: Tensor, rows: Tensor | None = None) -> Tensor:
        """Log-density of the latent of each feature. features ``(..., C)`` -> ``(...)`` (nats).

        Training mode: normflows' own ``log_prob`` (residual: its unbiased stochastic estimator). Eval mode:
        :meth:`latent_log_prob` with the configured estimator (deterministic).
        rows: optional bool mask ``(...)``: the flow runs on those rows only and the others are NaN. Every row
        is still batch-normalised together, so the selected rows get the values (and, through the batch
        statistics, the gradients) of a pass over all of them.
        """
        shape = features.shape[:-1]
        u = self.latent(features.reshape(-1, features.shape[-1]))
        if rows is None:
            return self._log_prob_of_latent(u, evidence=True).reshape(shape)
        if rows.shape != shape or rows.dtype != torch.bool:
            raise ValueError(
                f"rows must be a bool mask of shape {tuple(shape)}, got {rows.dtype} {tuple(rows.shape)}"
            )
        sel = rows.reshape(-1).nonzero().squeeze(-1)
        out = torch.full((len(u),), float("nan"), dtype=u.dtype, device=u.device)
        if len(sel):
            out = out.index_put((sel,), self._log_prob_of_latent(u[sel], evidence=True))
        return out.reshape(shape)

    @property
    def fits_separately(self) -> bool:
        """Whether the density fit (:meth:`density_loss`) is a pass of its own over detached features, so a
        training step needs the first pass's log-densities only where the evidence enters a loss (see
        ``rows`` of :meth:`log_prob`). False for the ``centered`` budget, whose running mean averages the
        first pass over every row."""
        return self.detach_loss_input and not self.detach_input and self.budget != "centered"

    def _log_prob_of_latent(self, u: Tensor, evidence: bool = False) -> Tensor:
        """:meth:`log_prob` of latents ``(M, H)`` -> ``(M,)``, by the mode's estimator; ``evidence``: the pass
        whose result becomes the evidence (see ``evidence_log_det_gradient``)."""
        if not self.training:
            return self.latent_log_prob(u)
        if evidence and not self.evidence_log_det_gradient:
            return self._log_prob_without_volume_gradient(u)
        return self.flow.log_prob(u)

    def _log_prob_without_volume_gradient(self, u: Tensor) -> Tensor:
        """normflows' training ``log_prob`` of latents ``(M, H)`` -> ``(M,)`` (same value, same random draws),
        with the residual blocks' log-dets detached: their value is estimated on a detached copy of each
        block's input, and the block's output ``z + g(z)`` keeps its graph."""
        log_q = torch.zeros(len(u), dtype=u.dtype, device=u.device)
        z = u
        for layer in reversed(self.flow.flows):
            if isinstance(layer, nf.flows.Residual) and layer.reverse:
                with torch.no_grad():
                    _, log_det = layer.inverse(z.detach())
                z = z + layer.iresblock.nnet(z)
            else:
                z, log_det = layer.inverse(z)
            log_q = log_q + log_det
        return log_q + self.flow.q0.log_prob(z)

    def latent_log_prob(self, u: Tensor, estimator: str | None = None) -> Tensor:
        """Deterministic log-density of latents ``u (M, H)`` -> ``(M,)``; ``estimator`` overrides the
        configured one.

        Non-residual families use normflows' closed-form log-det (``estimator`` must then be ``"exact"``).
        """
        estimator = self.estimator if estimator is None else estimator
        if estimator not in ESTIMATORS or (self.family != "residual" and estimator != "exact"):
            raise ValueError(f"estimator {estimator!r} is not available for family {self.family!r}")
        if self.family != "residual":
            return self.flow.log_prob(u)
        log_q = torch.zeros(len(u), dtype=u.dtype, device=u.device)
        z = u
        with torch.enable_grad():  # the log-dets need vector-Jacobian products, also under no_grad
            for layer in reversed(self.flow.flows):
                if isinstance(layer, nf.flows.Residual) and layer.reverse:
                    net = layer.iresblock.nnet
                    if estimator == "exact":
                        z, log_det = residual_log_det_exact(net, z)
                    else:
                        z, log_det = residual_log_det_series(net, z, self.probes, self.eval_terms)
                else:
                    z, log_det = layer.inverse(z)
                log_q = log_q + log_det
        return log_q + self.flow.q0.log_prob(z)

    def log_evidence(self, features: Tensor) -> Tensor:
        """``log m = clamp(log N_H + log f(u))``, ``(...)`` for features ``(..., C)``.

        Detached unless ``evidence_gradient`` (the flow is then trained by :meth:`loss` alone).
        """
        return self.evidence_from_log_prob(self.log_prob(features))

    def evidence_from_log_prob(self, log_prob: Tensor) -> Tensor:
        """``log m`` from an already computed :meth:`log_prob` (one flow pass serves evidence and loss)."""
        log_m = straight_through_clamp(self.log_budget_of(log_prob) + log_prob, *self.log_evidence_range)
        return log_m if self.evidence_gradient else log_m.detach()

    def log_budget_of(self, log_prob: Tensor) -> Tensor | float:
        """``log N_H`` for this batch's ``log_prob (...)``: a constant, or for ``budget="centered"``
        ``target_log_evidence`` minus the running mean (updated here from ``log_prob`` in training mode)."""
        if self.budget != "centered":
            return self.log_budget
        if self.training and log_prob.numel():
            lp = log_prob.detach().float()
            finite = lp.isfinite()
            batch = torch.where(finite, lp, 0.0).sum() / finite.sum().clamp(min=1)  # no host sync
            running_update_(self.log_prob_center, batch, finite.any())
        center = self.log_prob_center.nan_to_num(0.0)  # never trained: no centring
        return self.target_log_evidence - center

    def loss(self, features: Tensor) -> Tensor:
        """Forward KL to the data, up to a constant: ``-mean log f(u)``."""
        return -self._log_prob_of_latent(self.latent(features.reshape(-1, features.shape[-1]))).mean()

    def density_loss(self, features: Tensor, log_prob: Tensor | None = None) -> Tensor:
        """The training KL term of features ``(..., C)``: :meth:`loss`, on detached features where
        ``detach_loss_input`` asks for it (a second flow pass when the input is not detached already).
        log_prob: this batch's :meth:`log_prob` of ``features``, reused where it has the right graph.

        The second pass normalises every row with the batch's statistics, as the first did (same values),
        but leaves the input BatchNorm's running statistics alone, so they move once per step, not twice;
        then the flow runs on ``loss_subset`` of the rows."""
        detached_pass = self.detach_loss_input and not self.detach_input
        if log_prob is not None and not detached_pass:
            return -log_prob.mean()
        if not detached_pass:
            return self.loss(features)
        momentum, self.norm.momentum = self.norm.momentum, 0.0  # running <- running + 0 (batch - running)
        try:
            u = self.latent(features.detach().reshape(-1, features.shape[-1]))
        finally:
            self.norm.momentum = momentum
        if self.loss_subset is not None and len(u) > self.loss_subset:
            u = u[torch.randperm(len(u), device=u.device)[: self.loss_subset]]
        return -self._log_prob_of_latent(u).mean()

    def update_lipschitz(self, n_iterations: int = 5) -> None:
        """Re-project every Lipschitz layer (call after each optimiser step; a no-op without residual
        blocks).
        """
        if self.family == "residual":
            nf.utils.update_lipschitz(self.flow, n_iterations)


def running_update_(stat: Tensor, batch: Tensor, valid: Tensor) -> None:
    """In place: ``stat <- stat + CENTER_MOMENTUM (batch - stat)`` (``batch`` where ``stat`` is still NaN),
    unchanged where the 0-d bool ``valid`` is False. Runs on the device, no host sync."""
    new = torch.where(stat.isnan(), batch, stat + CENTER_MOMENTUM * (batch - stat))
    stat.copy_(torch.where(valid, new, stat))


def _vjp_input(x: Tensor) -> tuple[Tensor, bool]:
    """The input to differentiate at, and whether the caller needs a graph through the result (read before
    the callee turns grad mode on for its VJPs)."""
    needs_graph = torch.is_grad_enabled() and x.requires_grad
    return (x if needs_graph else x.detach().requires_grad_(True)), needs_graph


def residual_log_det_exact(net: nn.Module, x: Tensor) -> tuple[Tensor, Tensor]:
    """``y = x + g(x)`` ``(M, d)`` and ``log |det(I + dg/dx)|`` ``(M,)`` exactly, for x ``(M, d)`` (d VJPs,
    then slogdet).

    Works under ``torch.no_grad()`` too; the results carry a graph only when x does (and grad mode is on).
    """
    xi, needs_graph = _vjp_input(x)
    d = x.shape[1]
    with torch.enable_grad():
        g = net(xi)
        rows = [
            torch.autograd.grad(g[:, i].sum(), xi, retain_graph=True, create_graph=needs_graph)[0]
            for i in range(d)
        ]
    jac = torch.stack(rows, dim=1)  # (M, d, d): jac[m, i, j] = dg_i / dx_j
    eye = torch.eye(d, dtype=x.dtype, device=x.device)
    log_det = _logabsdet(eye + jac)
    y = x + g
    if not needs_graph:
        y, log_det = y.detach(), log_det.detach()
    return y, log_det


def _logabsdet(a: Tensor) -> Tensor:
    """``log |det a|`` of a batch ``(M, d, d)`` -> ``(M,)``.

    On CPU, MKL's batched LU (torch 2.13 wheel) fails for d >= 160 ("Parameter 6 was incorrect on entry to
    SLASWP", then hangs), so matrices that large go one at a time (~1 ms each at d = 240).
    """
    if a.device.type != "cpu" or a.shape[-1] < 128:
        return torch.linalg.slogdet(a).logabsdet
    return torch.cat([torch.linalg.slogdet(a[i : i + 1]).logabsdet for i in range(len(a))])


def residual_log_det_series(net: nn.Module, x: Tensor, probes: Tensor, n_terms: int) -> tuple[Tensor, Tensor]:
    """``y = x + g(x)`` ``(M, d)`` and the truncated series ``sum_{k=1..K} (-1)^{k+1} tr(J^k) / k`` ``(M,)``.

    J = dg/dx at each point; ``tr(J^k) ~ sum_p v_p^T J^k v_p`` with probes ``(P, d)`` shared by all points
    (exact for the basis vectors). Costs one forward and ``P * n_terms`` VJPs; deterministic given the probes.
    The series converges to ``log det(I + J)`` because ``||J|| <= Lip(g) < 1``. Works under
    ``torch.no_grad()``.
    """
    xi, needs_graph = _vjp_input(x)
    log_det = torch.zeros(len(x), dtype=x.dtype, device=x.device)
    with torch.enable_grad():
        g = net(xi)
        for v in probes.to(x.dtype):
            v = v.expand_as(xi)
            w = v
            for k in range(1, n_terms + 1):
                w = torch.autograd.grad(g, xi, w, retain_graph=True, create_graph=needs_graph)[0]  # v^T J^k
                log_det = log_det + (-1) ** (k + 1) / k * (w * v).sum(-1)
    y = x + g
    if not needs_graph:
        y, log_det = y.detach(), log_det.detach()
    return y, log_det
