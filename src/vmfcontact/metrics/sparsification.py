"""Sparsification curves (Ilg et al. 2018): does the uncertainty rank the errors?

Sort samples by uncertainty, remove the most uncertain fraction f, and average the error of the rest:
``S(f)``. The oracle ``O(f)`` removes by true error. ``AUSC = int S df`` and ``AUSE = int (S - O) df``
(trapezoid over the fraction grid). ``gap_closed = (R - AUSC) / (R - (AUSC - AUSE))`` is the part of the gap
between a random ranking (a flat curve at the mean error: ``R = mean error x (f_last - f_first)``) and the
oracle that the ranking closes: 1 for the oracle, 0 for a random or constant uncertainty, negative for a
ranking worse than random. Defaults follow the vMF-Contact authors: fractions 0, 0.05, ..., 0.95,
no normalisation, errors in degrees (see :func:`angular_error_deg`).

Conventions made explicit here:

* at fraction f the ``floor(f n)`` most uncertain samples are removed;
* samples with *equal* uncertainty are removed together in expectation (their errors are averaged over the
  tie), so the curve does not depend on the order samples arrived in, and a constant uncertainty gives a
  flat curve;
* non-finite (error, uncertainty) pairs are dropped and counted.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from scipy.optimize import brentq
from torch import Tensor
from torchmetrics import Metric
from torchmetrics.utilities import dim_zero_cat

from vmfcontact.io import atomic_path

__all__ = [
    "Sparsification",
    "sparsification",
    "default_fractions",
    "angular_error_deg",
    "plot_sparsification",
    "gap_interval",
    "max_mean_angle_deg",
]


def default_fractions(num: int = 20, stop: float = 1.0) -> Tensor:
    """``num`` fractions ``0, stop/num, ..., stop (num-1)/num`` (the authors' 0, 0.05, ..., 0.95 by
    default)."""
    return torch.arange(num, dtype=torch.float64) * (stop / num)


def angular_error_deg(a: Tensor, b: Tensor) -> Tensor:
    """Angle in degrees between direction vectors a, b ``(..., 3)`` (need not be unit); ``(...)``.

    Uses ``atan2(|a x b|, a.b)``, accurate at 0 and 180 degrees where ``acos`` is not.
    """
    cross = torch.linalg.cross(a, b, dim=-1).norm(dim=-1)
    return torch.rad2deg(torch.atan2(cross, (a * b).sum(-1)))


@functools.cache
def _envelope_tangent() -> float:
    """t* (radians): the chord from (2, pi) is tangent to ``acos(1 - g)`` where
    ``t'(g*) = 1 / sin t* = (pi - t*) / (1 + cos t*)``; solved once."""
    return brentq(lambda t: (1.0 + math.cos(t)) - math.sin(t) * (math.pi - t), 0.1, math.pi / 2)


def max_mean_angle_deg(mean_one_minus_cos: float) -> float:
    """The largest mean angular error (degrees) of any set of errors whose mean ``1 - cos`` is given.

    Tables often quote the mean ``1 - cos`` while sparsification curves are in degrees; this bounds the one by
    the other. Over all distributions of the angle t on [0, pi] with ``E[1 - cos t] = c`` (c in [0, 2]), the
    maximum of ``E[t]`` is the concave envelope of ``t(g) = acos(1 - g)`` at ``g = c``: ``acos(1 - c)`` itself
    (all errors equal) up to the point g* where the chord to (2, pi) touches the curve, and that chord above
    it (some errors at 180 degrees). g* = 0.311 (t* = 46.4 degrees).
    """
    c = float(mean_one_minus_cos)
    if not 0.0 <= c <= 2.0:
        raise ValueError(f"mean 1 - cos must lie in [0, 2], got {mean_one_minus_cos!r}")
    t_star = _envelope_tangent()
    g_star = 1.0 - math.cos(t_star)
    if c <= g_star:
        return math.degrees(math.acos(1.0 - c))
    return math.degrees(t_star + (c - g_star) * (math.pi - t_star) / (2.0 - g_star))


def _check_fractions(fractions: Tensor) -> Tensor:
    f = torch.as_tensor(fractions, dtype=torch.float64).flatten()
    if (
        f.numel() < 2
        or not bool(torch.isfinite(f).all())
        or f.min() < 0
        or f.max() >= 1
        or not bool((f.diff() > 0).all())
    ):
        raise ValueError(f"fractions must be >= 2 increasing values in [0, 1), got {f.tolist()}")
    return f


def _kept_means(sorted_error: Tensor, n_keep: Tensor) -> Tensor:
    """Mean of the first ``n_keep`` entries of a float64 vector, for each n_keep."""
    cum = torch.cumsum(sorted_error, 0)
    return cum[n_keep - 1] / n_keep.to(cum.dtype)


def sparsification(
    error: Tensor, uncertainty: Tensor, fractions: Tensor | None = None, normalize: bool = False
) -> dict[str, Tensor]:
    """Sparsification curve, oracle, AUSC and AUSE of finite 1-D ``error`` ranked by ``uncertainty``.

    Higher uncertainty = less trustworthy. ``normalize=True`` divides curve and oracle by the full-set
    mean error. Returns float64 tensors: ``ausc``, ``ause``, ``ausc_random``, ``gap_closed`` (scalars; see the
    module docstring), ``fractions``, ``curve``, ``oracle`` (each ``(F,)``); NaN everywhere when there are no
    samples, and ``gap_closed`` NaN when the oracle is no better than random (all errors equal).
    """
    f = _check_fractions(default_fractions() if fractions is None else fractions)
    e = error.detach().flatten().to(torch.float64)
    u = uncertainty.detach().flatten().to(torch.float64)
    n = e.numel()
    if n == 0:
        nan = torch.full_like(f, math.nan)
        return {
            "ausc": nan[0],
            "ause": nan[0],
            "ausc_random": nan[0],
            "gap_closed": nan[0],
            "fractions": f,
            "curve": nan,
            "oracle": nan.clone(),
        }
    f = f.to(e.device)
    n_keep = n - torch.floor(f * n + 1e-9).long()
    order = torch.argsort(u, stable=True)
    u_sorted, e_by_u = u[order], e[order]
    _, inverse, counts = torch.unique_consecutive(u_sorted, return_inverse=True, return_counts=True)
    tie_mean = (
        torch.zeros(len(counts), dtype=e.dtype, device=e.device).index_add_(0, inverse, e_by_u) / counts
    )
    curve = _kept_means(tie_mean[inverse], n_keep)
    oracle = _kept_means(torch.sort(e).values, n_keep)
    if normalize:
        scale = e.mean()
        curve, oracle = curve / scale, oracle / scale
    ausc, ause = torch.trapezoid(curve, f), torch.trapezoid(curve - oracle, f)
    random = (torch.ones_like(e[0]) if normalize else e.mean()) * (f[-1] - f[0])  # a flat curve at the mean
    span = random - (ausc - ause)  # random minus oracle
    gap = (
        (random - ausc) / span
        if float(span) > 1e-12 * max(1.0, float(random))
        else torch.full_like(ausc, math.nan)
    )
    return {
        "ausc": ausc,
        "ause": ause,
        "ausc_random": random,
        "gap_closed": gap,
        "fractions": f,
        "curve": curve,
        "oracle": oracle,
    }


def gap_interval(
    error: Tensor,
    uncertainty: Tensor,
    groups: Tensor,
    confidence: float = 0.95,
    n_resamples: int = 1000,
    seed: int = 0,
    fractions: Tensor | None = None,
) -> tuple[float, float]:
    """Percentile bootstrap interval of :func:`sparsification`'s ``gap_closed``, resampling whole groups.

    error, uncertainty, groups: 1-D, equal length; groups: an integer id per sample, e.g. its scene. Samples
    of one scene share its objects and view, so they are not independent: the interval draws scenes with
    replacement (``scipy.stats.bootstrap`` over the group ids) and keeps each drawn scene's samples together.
    Non-finite pairs are dropped. Returns ``(low, high)``; NaN where fewer than 2 groups remain or a resample
    leaves the gap undefined (all its errors equal).
    """
    from scipy.stats import bootstrap

    e, u, g = (torch.as_tensor(x).detach().flatten() for x in (error, uncertainty, groups))
    if not (e.shape == u.shape == g.shape):
        raise ValueError(
            f"error, uncertainty and groups must be 1-D of equal length, got {tuple(e.shape)}, "
            f"{tuple(u.shape)} and {tuple(g.shape)}"
        )
    ok = torch.isfinite(e) & torch.isfinite(u)  # as Sparsification.update: non-finite pairs are dropped
    e, u, g = e[ok].to(torch.float64), u[ok].to(torch.float64), g[ok]
    ids, inverse = torch.unique(g, return_inverse=True)
    if len(ids) < 2:
        return math.nan, math.nan
    members = [torch.nonzero(inverse == i).flatten() for i in range(len(ids))]

    def gap(drawn) -> float:
        rows = torch.cat([members[int(i)] for i in drawn])
        return float(sparsification(e[rows], u[rows], fractions)["gap_closed"])

    res = bootstrap(
        (torch.arange(len(ids)).numpy(),),
        gap,
        n_resamples=n_resamples,
        confidence_level=confidence,
        method="percentile",
        vectorized=False,
        rng=np.random.default_rng(seed),
    )
    ci = res.confidence_interval
    return float(ci.low), float(ci.high)


class Sparsification(Metric):
    """torchmetrics ``Metric`` pooling (error, uncertainty) pairs over updates and DDP ranks.

    ``update(error (n,), uncertainty (n,))``; ``compute()`` returns :func:`sparsification`'s dict plus
    ``num_samples`` and ``num_nonfinite`` (pairs dropped because either value was NaN/inf).
    States are lists concatenated across ranks (AUSE does not decompose over batches or ranks).
    """

    is_differentiable = False
    higher_is_better = False
    full_state_update = False

    def __init__(
        self, fractions: Sequence[float] | Tensor | None = None, normalize: bool = False, **kwargs
    ) -> None:
        super().__init__(**kwargs)
        self.fractions = _check_fractions(
            default_fractions() if fractions is None else torch.as_tensor(fractions)
        )
        self.normalize = normalize
        self.add_state("error", default=[], dist_reduce_fx="cat")
        self.add_state("uncertainty", default=[], dist_reduce_fx="cat")
        self.add_state("num_nonfinite", default=torch.tensor(0, dtype=torch.long), dist_reduce_fx="sum")

    def update(self, error: Tensor, uncertainty: Tensor) -> None:  # type: ignore[override]
        """Add samples: error and uncertainty, 1-D tensors of equal length."""
        if error.ndim != 1 or uncertainty.ndim != 1 or error.shape != uncertainty.shape:
            raise ValueError(
                f"error and uncertainty must be 1-D of equal length, got {tuple(error.shape)} and "
                f"{tuple(uncertainty.shape)}"
            )
        error, uncertainty = error.detach(), uncertainty.detach()
        ok = torch.isfinite(error) & torch.isfinite(uncertainty)
        self.num_nonfinite += (~ok).sum()
        self.error.append(error[ok].to(torch.float64))
        self.uncertainty.append(uncertainty[ok].to(torch.float64))

    def _sync_dist(self, *args: Any, **kwargs: Any) -> None:
        # a rank without samples sends an empty float64 tensor: torchmetrics' own filler has the default dtype
        # (float32), and gathering float32 next to float64 breaks the collective (gloo aborts, NCCL hangs)
        for name in ("error", "uncertainty"):
            if isinstance(getattr(self, name), list) and not getattr(self, name):
                setattr(self, name, [torch.zeros(0, dtype=torch.float64, device=self.device)])
        super()._sync_dist(*args, **kwargs)

    def compute(self) -> dict[str, Tensor]:  # type: ignore[override]
        e = (
            dim_zero_cat(self.error)
            if len(self.error)
            else torch.zeros(0, dtype=torch.float64, device=self.device)
        )
        u = dim_zero_cat(self.uncertainty) if len(self.uncertainty) else torch.zeros_like(e)
        out = sparsification(e, u, self.fractions, self.normalize)
        out["num_samples"] = torch.tensor(e.numel())
        out["num_nonfinite"] = self.num_nonfinite.clone()
        return out


def plot_sparsification(
    results: Mapping[str, Mapping[str, Tensor]] | Mapping[str, Tensor],
    path: str | Path | None = None,
    title: str = "Sparsification",
    ylabel: str = "mean error of kept samples",
):
    """Plot sparsification curve(s) and oracle(s); write a PNG when ``path`` is given. Returns the Figure.

    results: one :func:`sparsification` dict, or ``{label: dict}`` (e.g. aleatoric / epistemic / total).
    Uses matplotlib's Agg backend (headless).
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    if "curve" in results:
        results = {"": results}  # type: ignore[dict-item]
    fig, ax = plt.subplots(figsize=(5, 3.6), dpi=120)
    for i, (label, r) in enumerate(results.items()):  # type: ignore[union-attr]
        color = f"C{i}"
        f = r["fractions"].cpu().numpy()
        name = f"{label} " if label else ""
        ax.plot(
            f, r["curve"].cpu().numpy(), "-o", ms=3, color=color, label=f"{name}AUSC {float(r['ausc']):.3g}"
        )
        ax.plot(
            f,
            r["oracle"].cpu().numpy(),
            "--",
            color=color,
            alpha=0.6,
            label=f"{name}oracle (AUSE {float(r['ause']):.3g})",
        )
    return finish_figure(fig, ax, "fraction of samples removed", ylabel, title, path)


def finish_figure(fig, ax, xlabel: str, ylabel: str, title: str, path: str | Path | None):
    """Labels, grid, legend and layout of a one-axes metric figure; written atomically as a PNG when ``path``
    is given (a temporary file beside it, then renamed). Returns the figure."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    if path is not None:
        with atomic_path(path, suffix=".png") as tmp:
            fig.savefig(tmp)
    return fig
