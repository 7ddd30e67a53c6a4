"""The von Mises-Fisher distribution on the unit sphere S² (p = 3), numerically stable everywhere.

``vMF(x | mu, k) = C3(k) exp(k mu.x)`` with ``C3(k) = k / (4 pi sinh k)`` (the paper writes its inverse as
``Z``; its expected log-likelihood needs ``coth``, not artanh; its posterior mean is not a unit vector).

Conventions shared by every function:

* directions are ``(..., 3)`` tensors of unit vectors, concentrations ``(...)`` tensors in ``[0, inf)``;
  leading dimensions broadcast like any torch operation;
* float32 and float64 inputs give results of the same dtype; the special functions are evaluated in
  float64 internally (they are elementwise and cheap), so float32 results are correctly rounded and
  no cancellation happens at small or large concentrations;
* values *and* gradients are finite for every concentration in ``[0, 1e5]``, ``k = 0`` included
  (branches use the "double-where" pattern so the unused branch never produces inf/NaN gradients);
* bad input raises ``ValueError`` naming the argument: non-finite values, negative concentrations,
  a last dimension other than 3, or shapes that do not broadcast. Checks synchronise with the device;
  switch them off in hot loops with :func:`set_validation` once inputs are known to be good.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from vmfcontact.geometry import orthonormal_basis
from vmfcontact.ops._checks import value_checks

__all__ = [
    "log_normalizer",
    "mean_resultant_length",
    "predictive_circular_variance",
    "entropy",
    "log_prob",
    "expected_log_likelihood",
    "posterior_update",
    "sample",
    "set_validation",
]

_LOG_2PI = math.log(2.0 * math.pi)
_LOG_4PI = math.log(4.0 * math.pi)
# Below these concentrations the closed forms lose precision (or divide 0 by 0): use Taylor series.
# Truncation error of each series at its threshold is < 1e-17 relative (next term k^8 resp. k^11).
_SERIES_LOG_C3 = 1e-3
_SERIES_A3 = 5e-2
_VALIDATE = True


def set_validation(enabled: bool) -> None:
    """Turn the input checks of this module on (default) or off (saves device synchronisations)."""
    global _VALIDATE
    _VALIDATE = bool(enabled)


# ------------------------------------------------------------------------------------------ checks


def _check_finite(name: str, t: Tensor) -> None:
    if _VALIDATE and value_checks() and not bool(torch.isfinite(t).all()):
        raise ValueError(f"{name} contains non-finite values (NaN or inf)")


def _concentration(name: str, kappa: Tensor | float) -> Tensor:
    kappa = torch.as_tensor(kappa)
    if not kappa.is_floating_point():
        kappa = kappa.to(torch.get_default_dtype())
    _check_finite(name, kappa)
    if _VALIDATE and value_checks() and bool((kappa < 0).any()):
        raise ValueError(f"{name} must be >= 0 (got min {kappa.min().item():.4g})")
    return kappa


def _direction(name: str, v: Tensor) -> Tensor:
    v = torch.as_tensor(v)
    if not v.is_floating_point():
        v = v.to(torch.get_default_dtype())
    if v.ndim == 0 or v.shape[-1] != 3:
        raise ValueError(f"{name} must have shape (..., 3), got {tuple(v.shape)}")
    _check_finite(name, v)
    return v


def _broadcast(**shapes: torch.Size) -> torch.Size:
    try:
        return torch.broadcast_shapes(*shapes.values())
    except RuntimeError:
        desc = ", ".join(f"{k} {tuple(s)}" for k, s in shapes.items())
        raise ValueError(f"shapes do not broadcast: {desc}") from None


def _work(t: Tensor) -> Tensor:
    """Cast to the dtype the special functions are evaluated in (float64; float32 on MPS)."""
    return t.to(torch.float32 if t.device.type == "mps" else torch.float64)


# --------------------------------------------------------------------------------- special functions


def _log_c3_branches(kappa: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """float64 pieces of log C3: ``(small, series, closed_plus_k)``.

    ``series`` is log C3 itself (valid where ``small``);
    ``closed_plus_k = log k - log(2 pi) - log(1 - e^-2k)`` is ``log C3 + k`` (valid elsewhere). Keeping the
    ``+ k`` lets log-densities be formed as ``(log C3 + k) - k (1 - mu.x)`` without subtracting two numbers
    of size k.
    """
    small = kappa < _SERIES_LOG_C3
    ks = torch.where(small, kappa, torch.zeros_like(kappa))
    kl = torch.where(small, torch.ones_like(kappa), kappa)
    k2 = ks * ks
    series = -_LOG_4PI - k2 * (1.0 / 6.0 - k2 * (1.0 / 180.0 - k2 / 2835.0))
    closed_plus_k = torch.log(kl) - _LOG_2PI - torch.log(-torch.expm1(-2.0 * kl))
    return small, series, closed_plus_k


def _log_normalizer_plus_kappa(kappa: Tensor) -> Tensor:
    """``log C3(k) + k`` in float64."""
    small, series, closed_plus_k = _log_c3_branches(kappa)
    return torch.where(small, series + kappa, closed_plus_k)


def _a3(kappa: Tensor) -> Tensor:
    """``A3(k) = coth k - 1/k`` in float64 (series below 0.05)."""
    small = kappa < _SERIES_A3
    ks = torch.where(small, kappa, torch.zeros_like(kappa))
    kl = torch.where(small, torch.ones_like(kappa), kappa)
    k2 = ks * ks
    series = ks * (
        1.0 / 3.0 - k2 * (1.0 / 45.0 - k2 * (2.0 / 945.0 - k2 * (1.0 / 4725.0 - k2 * 2.0 / 93555.0)))
    )
    e = torch.exp(-2.0 * kl)
    coth = (1.0 + e) / (-torch.expm1(-2.0 * kl))
    return torch.where(small, series, coth - 1.0 / kl)


def log_normalizer(kappa: Tensor | float) -> Tensor:
    """``log C3(k) = log(k / (4 pi sinh k))``, the log of vMF's normalising constant on S².

    kappa: ``(...)`` concentrations >= 0. Returns ``(...)``; ``-log(4 pi)`` at k = 0.
    Its derivative is ``-A3(k)`` (see :func:`mean_resultant_length`).
    """
    kappa = _concentration("kappa", kappa)
    k = _work(kappa)
    small, series, closed_plus_k = _log_c3_branches(k)
    return torch.where(small, series, closed_plus_k - k).to(kappa.dtype)


def mean_resultant_length(kappa: Tensor | float) -> Tensor:
    """``A3(k) = coth k - 1/k``: ``E[x] = A3(k) mu`` for ``x ~ vMF(mu, k)``. In ``[0, 1)``, ``A3(0) = 0``.

    kappa: ``(...)`` concentrations >= 0. Returns ``(...)``.
    """
    kappa = _concentration("kappa", kappa)
    return _a3(_work(kappa)).to(kappa.dtype)


def predictive_circular_variance(kappa: Tensor | float, kappa_post: Tensor | float) -> Tensor:
    """Total uncertainty of a direction: ``1 - A3(k) A3(k')``, the circular variance of the predictive.

    The predictive draws a mean ``mu' ~ vMF(mu, k')`` (the posterior: epistemic) and then ``x ~ vMF(mu', k)``
    (the likelihood: aleatoric). Both are rotationally symmetric, so ``E[x] = A3(k) E[mu'] = A3(k) A3(k') mu``
    exactly, and ``1 - |E[x]|`` is in ``[0, 1]``: 0 when both are certain, 1 when either is uniform. For
    large concentrations it is ``~ 1/k + 1/k'``: the two variances add. kappa, kappa_post ``(...)`` >= 0
    (broadcast); evaluated in float64 (``1 - A3`` is ~1/k, below float32's resolution of 1 for k > 1e7).
    """
    kappa = _concentration("kappa", kappa)
    kappa_post = _concentration("kappa_post", kappa_post)
    out = 1.0 - _a3(_work(kappa)) * _a3(_work(kappa_post))
    return out.to(torch.promote_types(kappa.dtype, kappa_post.dtype))


def entropy(kappa: Tensor | float) -> Tensor:
    """Differential entropy (nats) of vMF(., k) on S²: ``H = -log C3(k) - k A3(k)``.

    Evaluated as ``log(2 pi / k) + 1 + log(1 - e^-2k) - 2k e^-2k / (1 - e^-2k)``, which has no
    cancellation for large k; series ``log(4 pi) - k²/6 + k⁴/60 - k⁶/567`` below 1e-3.
    Limits: ``log(4 pi)`` at 0 (uniform), ``log(2 pi e / k)`` for large k.
    kappa: ``(...)`` concentrations >= 0. Returns ``(...)``.
    """
    kappa = _concentration("kappa", kappa)
    k = _work(kappa)
    small = k < _SERIES_LOG_C3
    ks = torch.where(small, k, torch.zeros_like(k))
    kl = torch.where(small, torch.ones_like(k), k)
    k2 = ks * ks
    series = _LOG_4PI - k2 * (1.0 / 6.0 - k2 * (1.0 / 60.0 - k2 / 567.0))
    one_minus_e = -torch.expm1(-2.0 * kl)
    closed = (
        _LOG_2PI
        - torch.log(kl)
        + 1.0
        + torch.log(one_minus_e)
        - 2.0 * kl * torch.exp(-2.0 * kl) / one_minus_e
    )
    return torch.where(small, series, closed).to(kappa.dtype)


# ----------------------------------------------------------------------------------- densities


def log_prob(x: Tensor, mu: Tensor, kappa: Tensor | float) -> Tensor:
    """``log vMF(x | mu, k)``. x, mu: ``(..., 3)`` unit vectors; kappa: ``(...)``. Returns the broadcast
    ``(...)``.
    """
    x = _direction("x", x)
    mu = _direction("mu", mu)
    kappa = _concentration("kappa", kappa)
    _broadcast(x=x.shape[:-1], mu=mu.shape[:-1], kappa=kappa.shape)
    dtype = torch.promote_types(torch.promote_types(x.dtype, mu.dtype), kappa.dtype)
    k = _work(kappa)
    cos = (_work(x) * _work(mu)).sum(-1)
    return (_log_normalizer_plus_kappa(k) - k * (1.0 - cos)).to(dtype)


def expected_log_likelihood(
    x: Tensor, mu_post: Tensor, kappa_post: Tensor | float, kappa: Tensor | float
) -> Tensor:
    """``E_{mu ~ vMF(mu_post, kappa_post)}[log vMF(x | mu, kappa)]
    = log C3(kappa) + kappa A3(kappa_post) x.mu_post``.

    x: ``(..., 3)`` unit observations (ground-truth baselines); mu_post: ``(..., 3)`` posterior mean
    direction (unit for the exact update; the paper's update may give ``||mu_post|| < 1``, which is used as
    given); kappa_post: ``(...)`` posterior concentration; kappa: ``(...)`` likelihood concentration.
    Returns ``(...)``. The paper's "tanh^-1(k')" is ``coth k'`` inside ``A3``, not artanh.
    """
    x = _direction("x", x)
    mu_post = _direction("mu_post", mu_post)
    kappa_post = _concentration("kappa_post", kappa_post)
    kappa = _concentration("kappa", kappa)
    _broadcast(x=x.shape[:-1], mu_post=mu_post.shape[:-1], kappa_post=kappa_post.shape, kappa=kappa.shape)
    dtype = torch.promote_types(torch.promote_types(x.dtype, mu_post.dtype), kappa.dtype)
    dtype = torch.promote_types(dtype, kappa_post.dtype)
    k = _work(kappa)
    r = _a3(_work(kappa_post)) * (_work(x) * _work(mu_post)).sum(-1)
    return (_log_normalizer_plus_kappa(k) - k * (1.0 - r)).to(dtype)


def posterior_update(
    mu0: Tensor, kappa0: Tensor | float, mu: Tensor, evidence: Tensor | float, exact: bool = True
) -> tuple[Tensor, Tensor]:
    """Bayesian update of a vMF prior over the mean direction by evidence ``m`` pointing along ``mu``.

    mu0: ``(..., 3)`` prior mean (unit); kappa0: ``(...)`` prior concentration; mu: ``(..., 3)`` likelihood
    mean (unit); evidence: ``(...)`` pseudo-count m >= 0. Returns ``(mu_post (..., 3), kappa_post (...))``.

    * ``exact=True`` (default): the conjugate update. Natural parameter ``eta = k0 mu0 + m mu``,
      ``kappa_post = ||eta||``, ``mu_post = eta / ||eta||`` (unit). Where ``eta = 0`` (no information
      at all) ``mu_post = mu0`` and ``kappa_post = 0``.
    * ``exact=False``: the paper's form ``mu_post = eta / (k0 + m)``, ``kappa_post = k0 + m``.
      ``mu_post`` is *not* unit unless mu is parallel to mu0; both forms share ``kappa_post mu_post = eta``
      and ``kappa_post`` differs by at most ``2 min(k0, m)``. Where ``k0 + m`` is 0 or denormal (below the
      dtype's smallest normal number), ``mu_post = mu0``.
    """
    mu0 = _direction("mu0", mu0)
    mu = _direction("mu", mu)
    kappa0 = _concentration("kappa0", kappa0)
    evidence = _concentration("evidence", evidence)
    _broadcast(mu0=mu0.shape[:-1], kappa0=kappa0.shape, mu=mu.shape[:-1], evidence=evidence.shape)
    eta = kappa0.unsqueeze(-1) * mu0 + evidence.unsqueeze(-1) * mu
    if exact:
        norm2 = (eta * eta).sum(-1, keepdim=True)
        empty = norm2 <= torch.finfo(eta.dtype).tiny
        safe2 = torch.where(empty, torch.ones_like(norm2), norm2)
        kappa_post = torch.where(empty, torch.zeros_like(norm2), safe2.sqrt()).squeeze(-1)
        mu_post = torch.where(empty, mu0.expand_as(eta), eta * safe2.rsqrt())
        return mu_post, kappa_post
    total = (kappa0 + evidence).unsqueeze(-1).expand(eta.shape[:-1] + (1,))
    # below the smallest normal number the division's gradient (-eta / total^2) overflows to inf/NaN
    empty = total <= torch.finfo(total.dtype).tiny
    safe = torch.where(empty, torch.ones_like(total), total)
    mu_post = torch.where(empty, mu0.expand_as(eta), eta / safe)
    return mu_post, total.squeeze(-1)


@torch.no_grad()
def sample(mu: Tensor, kappa: Tensor | float, n: int, generator: torch.Generator | None = None) -> Tensor:
    """Exact samples of vMF(mu, kappa) on S² (Wood's method, closed form in 3-D).

    mu: ``(..., 3)`` unit means; kappa: ``(...)``. Returns ``(n, ...broadcast..., 3)`` unit vectors, in
    mu's dtype and device. ``generator`` makes the draw reproducible.
    The cosine to the mean is ``w = 1 + log(u + (1 - u) e^-2k) / k`` with u ~ U(0, 1) (``w = 2u - 1`` as
    k -> 0); the azimuth is uniform.
    """
    mu = _direction("mu", mu)
    kappa = _concentration("kappa", kappa)
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    batch = _broadcast(mu=mu.shape[:-1], kappa=kappa.shape)
    mu = mu.expand(batch + (3,))
    k = _work(kappa).to(mu.device).expand(batch)
    shape = (n,) + tuple(batch)
    u = torch.rand(shape, generator=generator, dtype=torch.float64, device=mu.device)
    phi = 2.0 * math.pi * torch.rand(shape, generator=generator, dtype=torch.float64, device=mu.device)
    tiny = k < 1e-8
    ks = torch.where(tiny, torch.ones_like(k), k)
    w = torch.where(tiny, 2.0 * u - 1.0, 1.0 + torch.log1p((1.0 - u) * torch.expm1(-2.0 * ks)) / ks)
    w = w.clamp(-1.0, 1.0)
    e1, e2 = orthonormal_basis(_work(mu))
    s = torch.sqrt((1.0 - w * w).clamp_min(0.0)).unsqueeze(-1)
    x = w.unsqueeze(-1) * _work(mu) + s * (
        torch.cos(phi).unsqueeze(-1) * e1 + torch.sin(phi).unsqueeze(-1) * e2
    )
    return torch.nn.functional.normalize(x, dim=-1).to(mu.dtype)
