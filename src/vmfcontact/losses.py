"""The training objectives of vMF-Contact (paper Sec. III-D), one function each.

Per-contact losses take ``(...)``-shaped batches of contacts (e.g. ``(B, N')``) and reduce them with an
optional ``weight`` (same shape; 0 drops a contact, e.g. an unmatched one) by ``reduction``:
``"mean"`` (weighted mean; 0 when every weight is 0), ``"sum"``, or ``"none"`` (per-contact values).
Directions are unit vectors ``(..., 3)``; widths in metres.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from vmfcontact.distributions import vmf
from vmfcontact.ops import square_distance

__all__ = [
    "cosine_loss",
    "nll_loss",
    "bayesian_loss",
    "approach_bin_loss",
    "width_loss",
    "score_loss",
    "chamfer_distance",
    "chamfer_distance_reference",
]


def _reduce(loss: Tensor, weight: Tensor | None, reduction: str) -> Tensor:
    if weight is not None:
        try:
            weight = weight.to(loss.dtype).expand_as(loss)
        except RuntimeError:
            raise ValueError(
                f"weight of shape {tuple(weight.shape)} does not match the loss {tuple(loss.shape)}"
            ) from None
        loss = loss * weight
    if reduction == "none":
        return loss
    if reduction == "sum":
        return loss.sum()
    if reduction == "mean":
        if weight is None:
            return loss.mean()
        # no weight at all (e.g. no contact matched in the batch): 0 with zero gradient. A tiny clamp of the
        # denominator instead would scale the gradient by ~1e38, overflow, and turn 0 * inf into NaN.
        den = weight.sum()
        empty = den <= 0
        return torch.where(
            empty, loss.sum() * 0.0, loss.sum() / torch.where(empty, torch.ones_like(den), den)
        )
    raise ValueError(f"reduction must be 'mean', 'sum' or 'none', got {reduction!r}")


def cosine_loss(mu: Tensor, target: Tensor, weight: Tensor | None = None, reduction: str = "mean") -> Tensor:
    """``1 - b.mu``: the deterministic baseline loss. mu, target: ``(..., 3)`` unit vectors."""
    return _reduce(1.0 - (mu * target).sum(-1), weight, reduction)


def nll_loss(
    mu: Tensor, kappa: Tensor, target: Tensor, weight: Tensor | None = None, reduction: str = "mean"
) -> Tensor:
    """``-log vMF(b | mu, kappa)``: the first-order (likelihood) baseline loss.

    mu, target: ``(..., 3)`` unit vectors; kappa: ``(...)`` likelihood concentration.
    """
    return _reduce(-vmf.log_prob(target, mu, kappa), weight, reduction)


def bayesian_loss(
    mu_post: Tensor,
    kappa_post: Tensor,
    kappa: Tensor,
    target: Tensor,
    gamma: float = 1e-6,
    weight: Tensor | None = None,
    reduction: str = "mean",
) -> Tensor:
    """``-E_{mu ~ vMF(mu_post, kappa_post)}[log vMF(b | mu, kappa)] - gamma H(vMF(kappa_post))``.

    The NatPN Bayesian loss (paper Eqs. ell + entropy). mu_post: ``(..., 3)`` posterior mean; kappa_post:
    ``(...)`` posterior concentration; kappa: ``(...)`` likelihood concentration; target: ``(..., 3)``.
    gamma: entropy regulariser (1e-6 in the authors' code, 1e-5 in NatPN).
    """
    ell = vmf.expected_log_likelihood(target, mu_post, kappa_post, kappa)
    return _reduce(-ell - gamma * vmf.entropy(kappa_post), weight, reduction)


def approach_bin_loss(
    scores: Tensor,
    approach: Tensor,
    bin_vectors: Tensor,
    weight: Tensor | None = None,
    reduction: str = "mean",
) -> Tensor:
    """Soft approach-bin regression ``sum_t (delta_t - a.a_t)^2``.

    scores: ``(..., T)`` predicted bin scores; approach: ``(..., 3)`` ground-truth approach (unit);
    bin_vectors: ``(..., T, 3)`` the T candidate approach directions of each contact (unit, perpendicular to
    its baseline). Returns per contact the sum over bins, reduced.
    """
    if scores.shape[-1] != bin_vectors.shape[-2] or bin_vectors.shape[-1] != 3:
        raise ValueError(
            f"scores (..., T) and bin_vectors (..., T, 3) disagree: {tuple(scores.shape)} "
            f"vs {tuple(bin_vectors.shape)}"
        )
    target = (bin_vectors * approach.unsqueeze(-2)).sum(-1)
    return _reduce(((scores - target) ** 2).sum(-1), weight, reduction)


def width_loss(
    pred: Tensor, target: Tensor, weight: Tensor | None = None, reduction: str = "mean", quantile: float = 0.5
) -> Tensor:
    """L1 on the grasp width (metres), or its quantile form. pred, target: ``(...)``.

    ``quantile`` q in (0, 1): the pinball loss ``2 max(q d, (q - 1) d)`` with ``d = target - pred``, whose
    minimiser is the q-quantile of the target (0.5: the median, and exactly L1). Above 0.5 a width is
    penalised more for falling short than for overshooting: a short width puts the far finger, behind the
    object's hidden side, into it, while an overshoot moves the near finger towards the visible side, which
    the predictor's swept-hand check sees."""
    if not 0.0 < quantile < 1.0:
        raise ValueError(f"width quantile must be in (0, 1), got {quantile}")
    d = target - pred
    if quantile == 0.5:
        return _reduce(d.abs(), weight, reduction)
    return _reduce(2.0 * torch.maximum(quantile * d, (quantile - 1.0) * d), weight, reduction)


def score_loss(
    logits: Tensor, target: Tensor, weight: Tensor | None = None, reduction: str = "mean"
) -> Tensor:
    """Binary cross-entropy of the grasp score. logits: ``(...)`` pre-sigmoid; target: ``(...)`` in [0, 1]
    (1 for contacts matched to a ground-truth grasp, 0 for unmatched ones)."""
    return _reduce(
        F.binary_cross_entropy_with_logits(logits, target.to(logits.dtype), reduction="none"),
        weight,
        reduction,
    )


def _check_chamfer(
    pred: Tensor, target: Tensor, pred_mask: Tensor | None, target_mask: Tensor | None, point_reduction: str
) -> tuple[Tensor, Tensor]:
    if (
        pred.ndim != 3
        or target.ndim != 3
        or pred.shape[-1] != 3
        or target.shape[-1] != 3
        or len(pred) != len(target)
    ):
        raise ValueError(
            f"pred (B, P, 3) and target (B, Q, 3) expected, got {tuple(pred.shape)} and {tuple(target.shape)}"
        )
    if point_reduction not in ("mean", "sum"):
        raise ValueError(f"point_reduction must be 'mean' or 'sum', got {point_reduction!r}")
    b, p, _ = pred.shape
    q = target.shape[1]
    pm = torch.ones(b, p, dtype=torch.bool, device=pred.device) if pred_mask is None else pred_mask.bool()
    tm = torch.ones(b, q, dtype=torch.bool, device=pred.device) if target_mask is None else target_mask.bool()
    if pm.shape != (b, p) or tm.shape != (b, q):
        raise ValueError(f"masks must be (B, P) and (B, Q), got {tuple(pm.shape)} and {tuple(tm.shape)}")
    return pm, tm


def _chamfer_sides(d_pt: Tensor, d_tp: Tensor, pm: Tensor, tm: Tensor, point_reduction: str) -> Tensor:
    """Both directions' nearest squared distances ``(b, P)``, ``(b, Q)`` -> ``(b,)``, masked and reduced."""
    valid = pm.any(-1) & tm.any(-1)
    d_pt = torch.where(pm & valid[:, None], d_pt, torch.zeros_like(d_pt))
    d_tp = torch.where(tm & valid[:, None], d_tp, torch.zeros_like(d_tp))
    sp, st = d_pt.sum(-1), d_tp.sum(-1)
    if point_reduction == "mean":
        sp = sp / pm.sum(-1).clamp_min(1)
        st = st / tm.sum(-1).clamp_min(1)
    return sp + st


def chamfer_distance(
    pred: Tensor,
    target: Tensor,
    pred_mask: Tensor | None = None,
    target_mask: Tensor | None = None,
    point_reduction: str = "mean",
    chunk_elements: int = 1 << 24,
) -> Tensor:
    """Extended (squared-L2, two-sided) Chamfer distance between batches of patches.

    pred: ``(B, P, 3)`` reconstructed patches; target: ``(B, Q, 3)`` ground-truth patches (metres).
    pred_mask ``(B, P)`` / target_mask ``(B, Q)``: True for real points (ragged patches are padded).
    ``point_reduction="mean"`` averages each direction over its points (PoinTr's CD-L2);
    ``"sum"`` sums them (the paper's formula). Returns ``(B,)`` in square metres; a patch with no real
    point on either side scores 0 (weight it out with the masks' ``any(-1)``).
    Differences are formed directly (no ``|p|^2 + |q|^2 - 2pq`` expansion, which cancels in float32 for
    millimetre gaps at tabletop coordinates). The nearest neighbours are found without autograd
    (``chunk_elements`` distances at a time over B), then only the matched pairs are recomputed with
    gradients: the value and gradient of :func:`chamfer_distance_reference`, without a backward pass
    through the full distance matrix.
    """
    pm, tm = _check_chamfer(pred, target, pred_mask, target_mask, point_reduction)
    b, p, _ = pred.shape
    q = target.shape[1]
    if b == 0:
        return pred.new_zeros(0)
    nn_pt = torch.empty(b, p, dtype=torch.long, device=pred.device)  # nearest real target of each pred point
    nn_tp = torch.empty(b, q, dtype=torch.long, device=pred.device)  # nearest real pred point of each target
    step = max(1, chunk_elements // max(1, p * q * 3))
    with torch.no_grad():
        pd, td = pred.detach(), target.detach()
        big = torch.finfo(pred.dtype).max
        for s in range(0, b, step):
            d = square_distance(pd[s : s + step], td[s : s + step])  # (b, P, Q), as dx*dx + dy*dy + dz*dz
            dt = d.transpose(1, 2).contiguous()  # (b, Q, P): both minima along the contiguous dim
            if target_mask is not None:
                d.masked_fill_(~tm[s : s + step, None, :], big)
            if pred_mask is not None:
                dt.masked_fill_(~pm[s : s + step, None, :], big)
            nn_pt[s : s + step] = d.argmin(dim=2)
            nn_tp[s : s + step] = dt.argmin(dim=2)
    d_pt = ((pred - torch.gather(target, 1, nn_pt[..., None].expand(b, p, 3))) ** 2).sum(-1)  # (B, P)
    d_tp = ((torch.gather(pred, 1, nn_tp[..., None].expand(b, q, 3)) - target) ** 2).sum(-1)  # (B, Q)
    return _chamfer_sides(d_pt, d_tp, pm, tm, point_reduction)


def chamfer_distance_reference(
    pred: Tensor,
    target: Tensor,
    pred_mask: Tensor | None = None,
    target_mask: Tensor | None = None,
    point_reduction: str = "mean",
    chunk_elements: int = 1 << 24,
) -> Tensor:
    """Reference for :func:`chamfer_distance` (same arguments and result): the minima are taken on the full
    distance matrix with autograd, ``chunk_elements`` at a time over B, so the backward pass goes through
    all ``B x P x Q`` distances."""
    pm, tm = _check_chamfer(pred, target, pred_mask, target_mask, point_reduction)
    b, p, _ = pred.shape
    q = target.shape[1]
    step = max(1, chunk_elements // max(1, p * q * 3))
    out = []
    for s in range(0, b, step):
        d = ((pred[s : s + step, :, None, :] - target[s : s + step, None, :, :]) ** 2).sum(-1)  # (b, P, Q)
        pmc, tmc = pm[s : s + step], tm[s : s + step]
        big = torch.finfo(d.dtype).max
        d_pt = d.masked_fill(~tmc[:, None, :], big).min(dim=2).values  # each pred point to its nearest target
        d_tp = d.masked_fill(~pmc[:, :, None], big).min(dim=1).values  # each target point to its nearest pred
        out.append(_chamfer_sides(d_pt, d_tp, pmc, tmc, point_reduction))
    return torch.cat(out) if out else pred.new_zeros(0)
