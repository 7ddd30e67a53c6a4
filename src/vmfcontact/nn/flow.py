"""Feature density -> evidence: a normflows residual flow on a trainable Gaussian-mixture base.

The paper puts a residual flow on the 240-d contact features. Evaluating a residual flow's log-density is
the hidden cost of "uncertainty in one forward pass": normflows' eval-mode estimator sums at least 21
power-series terms (design.md section 5, 12 s for 2000 x 240 features on 2 threads). We therefore follow
NatPN and model a small latent (``latent_dim``, default 16): the features are projected by a matrix with
orthonormal rows (a learned 16-d subspace; orthonormality stops the projection from collapsing the
latent onto a line, where every input, out-of-distribution ones included, would get the same high
density) and batch-normalised without affine parameters. In training the log-det is normflows' unbiased stochastic
estimator (Neumann-series gradients); in eval mode it is computed **exactly and deterministically**
(the latent Jacobian, ``latent_dim`` vector-Jacobian products, then ``slogdet``), so evidence is
reproducible and cheap. ``benchmarks/flow.py`` measures both against the full-dimensional flow.

Evidence: ``log m = clamp(log N_H + log f(u))`` with a clamp that keeps the gradient (straight-through),
and NatPN's budgets for ``log N_H``: ``constant`` (0), ``half_dim`` (H/2), ``dim`` (H), ``normal``
(``0.5 log(4 pi) H``), H the latent dimension.
"""

from __future__ import annotations

import math

import normflows as nf
import torch
from torch import Tensor, nn
from torch.nn.utils.parametrizations import orthogonal

__all__ = ["DensityFlow", "straight_through_clamp", "BUDGETS"]

BUDGETS = {
    "constant": lambda h: 0.0,
    "half_dim": lambda h: 0.5 * h,
    "dim": lambda h: float(h),
    "normal": lambda h: 0.5 * math.log(4 * math.pi) * h,
}


def straight_through_clamp(x: Tensor, lo: float, hi: float) -> Tensor:
    """``clamp(x, lo, hi)`` in the forward pass, identity gradient in the backward pass.

    Written as ``clamp(x) + (x - x.detach())`` (the second term is exactly 0), not ``x + (clamp(x) - x)``,
    which loses the clamped value to rounding when |x| is huge (e.g. -1e10 + 1e10 - 30 = 0 in float32).
    """
    return x.detach().clamp(lo, hi) + (x - x.detach())


class DensityFlow(nn.Module):
    """Density of contact features and the evidence it implies.

    Args:
        in_dim: feature size C of the contact features ``(..., C)``.
        latent_dim: size H of the projected latent the flow models; ``None`` models the features
            themselves (the paper's setting; slow to evaluate, see the module docstring).
        num_blocks: residual blocks (each followed by an elementwise affine).
        hidden_dim: width of each block's Lipschitz MLP (two hidden layers).
        n_modes: components of the trainable Gaussian-mixture base (20 in the paper).
        lipschitz_const: Lipschitz bound of each block's MLP (< 1 keeps it invertible).
        budget: certainty budget ``log N_H``, one of :data:`BUDGETS`.
        log_evidence_range: clamp of ``log m`` (straight-through).
        detach_input: the flow sees detached features, so neither its density loss nor the evidence reshapes
            the encoder (the encoder is trained by the prediction losses; the flow models what it produces).
        evidence_gradient: let the Bayesian loss's gradient reach the flow through the evidence (NatPN).
            Off by default: the flow is then a pure density estimator trained by its KL term. With it on,
            the Bayesian gradient outweighs the KL term (weight 1e-4) on the flow's parameters and the flow
            stops modelling the density: on real scenes its evidence ranked OOD objects *above* training
            objects, while the KL-trained flow ranks them below (tests/test_train.py).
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
        log_evidence_range: tuple[float, float] = (-30.0, 30.0),
        detach_input: bool = True,
        evidence_gradient: bool = False,
    ) -> None:
        super().__init__()
        if budget not in BUDGETS:
            raise ValueError(f"budget must be one of {sorted(BUDGETS)}, got {budget!r}")
        self.in_dim = in_dim
        self.latent_dim = latent_dim or in_dim
        self.detach_input = bool(detach_input)
        self.evidence_gradient = bool(evidence_gradient)
        if latent_dim and latent_dim > in_dim:
            raise ValueError(f"latent_dim ({latent_dim}) must not exceed in_dim ({in_dim})")
        self.proj = orthogonal(nn.Linear(in_dim, self.latent_dim, bias=False)) if latent_dim else nn.Identity()
        self.norm = nn.BatchNorm1d(self.latent_dim, affine=False)
        d, h = self.latent_dim, hidden_dim
        flows: list[nf.flows.Flow] = []
        for _ in range(num_blocks):
            net = nf.nets.LipschitzMLP([d, h, h, d], init_zeros=True, lipschitz_const=lipschitz_const)
            block = nf.flows.Residual(net, reduce_memory=True)
            # the power-series distribution's parameters are read with .item(): constants, not weights
            block.iresblock.geom_p.requires_grad_(False)
            block.iresblock.lamb.requires_grad_(False)
            # a trainable affine starting at the identity: the latent is already batch-normalised, and
            # ActNorm's data-dependent init would fire on whatever batch comes first (even in eval mode)
            flows += [block, nf.flows.AffineConstFlow((d,))]
        base = nf.distributions.GaussianMixture(n_modes, d, trainable=True)
        self.flow = nf.NormalizingFlow(base, flows).float()  # normflows' GMM parameters are float64
        self.budget = budget
        self.log_budget = BUDGETS[budget](d)
        self.log_evidence_range = (float(log_evidence_range[0]), float(log_evidence_range[1]))

    def latent(self, features: Tensor) -> Tensor:
        """Projected, normalised latent ``(M, H)`` of features ``(M, C)``."""
        if self.detach_input:
            features = features.detach()
        return self.norm(self.proj(features))

    def log_prob(self, features: Tensor) -> Tensor:
        """Log-density of the latent of each feature. features ``(..., C)`` -> ``(...)`` (nats).

        Training mode: normflows' stochastic estimator. Eval mode: exact log-det (deterministic).
        """
        shape = features.shape[:-1]
        u = self.latent(features.reshape(-1, features.shape[-1]))
        lp = self.flow.log_prob(u) if self.training else self._exact_log_prob(u)
        return lp.reshape(shape)

    def log_evidence(self, features: Tensor) -> Tensor:
        """``log m = clamp(log N_H + log f(u))``, ``(...)`` for features ``(..., C)``.

        Detached unless ``evidence_gradient`` (the flow is then trained by :meth:`loss` alone).
        """
        return self.evidence_from_log_prob(self.log_prob(features))

    def evidence_from_log_prob(self, log_prob: Tensor) -> Tensor:
        """``log m`` from an already computed :meth:`log_prob` (one flow pass serves evidence and loss)."""
        log_m = straight_through_clamp(self.log_budget + log_prob, *self.log_evidence_range)
        return log_m if self.evidence_gradient else log_m.detach()

    def loss(self, features: Tensor) -> Tensor:
        """Forward KL to the data, up to a constant: ``-mean log f(u)``."""
        return -self.log_prob(features).mean()

    def update_lipschitz(self, n_iterations: int = 5) -> None:
        """Re-project every Lipschitz layer (call after each optimiser step)."""
        nf.utils.update_lipschitz(self.flow, n_iterations)

    def _exact_log_prob(self, u: Tensor) -> Tensor:
        log_q = torch.zeros(len(u), dtype=u.dtype, device=u.device)
        z = u
        with torch.enable_grad():
            for flow in reversed(self.flow.flows):
                if isinstance(flow, nf.flows.Residual) and flow.reverse:
                    z, log_det = _residual_exact(flow.iresblock.nnet, z)
                else:
                    z, log_det = flow.inverse(z)
                log_q = log_q + log_det
        return log_q + self.flow.q0.log_prob(z)


def _residual_exact(net: nn.Module, x: Tensor) -> tuple[Tensor, Tensor]:
    """``y = x + g(x)`` and ``log |det(I + dg/dx)|`` exactly, for x ``(M, d)`` (d VJPs, then slogdet)."""
    needs_graph = torch.is_grad_enabled() and x.requires_grad
    xi = x if needs_graph else x.detach().requires_grad_(True)
    g = net(xi)
    d = x.shape[1]
    rows = [torch.autograd.grad(g[:, i].sum(), xi, retain_graph=True, create_graph=needs_graph)[0] for i in range(d)]
    jac = torch.stack(rows, dim=1)  # (M, d, d): jac[m, i, j] = dg_i / dx_j
    eye = torch.eye(d, dtype=x.dtype, device=x.device)
    log_det = torch.linalg.slogdet(eye + jac).logabsdet
    y = x + g
    if not needs_graph:
        y, log_det = y.detach(), log_det.detach()
    return y, log_det
