"""Losses against closed forms, brute force (SciPy KD-trees) and their definitions."""

import math

import numpy as np
import pytest
import torch
from scipy import stats
from scipy.spatial import cKDTree

from vmfcontact import losses
from vmfcontact.distributions import vmf


def _unit(*shape, g):
    return torch.nn.functional.normalize(torch.randn(*shape, 3, generator=g, dtype=torch.float64), dim=-1)


def test_cosine_loss_range_and_weights(generator):
    a, b = _unit(2, 50, g=generator), _unit(2, 50, g=generator)
    per = losses.cosine_loss(a, b, reduction="none")
    assert per.shape == (2, 50)
    assert (per >= 0).all()
    assert (per <= 2).all()
    torch.testing.assert_close(losses.cosine_loss(a, a), torch.tensor(0.0, dtype=torch.float64))
    torch.testing.assert_close(losses.cosine_loss(a, -a), torch.tensor(2.0, dtype=torch.float64))
    w = (torch.rand(2, 50, generator=generator) > 0.5).double()
    torch.testing.assert_close(losses.cosine_loss(a, b, weight=w), per[w.bool()].mean())
    # every weight zero (nothing matched): 0 with a zero, finite gradient even under a large loss weight
    a32 = a.float().requires_grad_()
    zero = losses.cosine_loss(a32, b.float(), weight=torch.zeros(2, 50))
    (10.0 * zero).backward()
    assert float(zero) == 0.0
    assert torch.isfinite(a32.grad).all()
    assert float(a32.grad.abs().max()) == 0.0


def test_nll_matches_scipy(generator):
    mu, x = _unit(g=generator), _unit(20, g=generator)
    k = torch.tensor(7.0, dtype=torch.float64)
    want = -stats.vonmises_fisher(mu.numpy(), 7.0).logpdf(x.numpy())
    np.testing.assert_allclose(
        losses.nll_loss(mu.expand(20, 3), k.expand(20), x, reduction="none").numpy(), want, rtol=1e-10
    )


def test_bayesian_loss_is_minus_ell_minus_gamma_entropy(generator):
    mu_post, x = _unit(30, g=generator), _unit(30, g=generator)
    kp = torch.rand(30, generator=generator, dtype=torch.float64) * 20
    k = torch.rand(30, generator=generator, dtype=torch.float64) * 20
    got = losses.bayesian_loss(mu_post, kp, k, x, gamma=0.3, reduction="none")
    want = -(
        torch.log(k / (4 * math.pi * torch.sinh(k)))
        + k * (1 / torch.tanh(kp) - 1 / kp) * (x * mu_post).sum(-1)
    )
    want = want - 0.3 * vmf.entropy(kp)
    torch.testing.assert_close(got, want)
    # at infinite posterior certainty the Bayesian loss tends to the NLL (gamma = 0)
    big = torch.full((30,), 1e5, dtype=torch.float64)
    torch.testing.assert_close(
        losses.bayesian_loss(mu_post, big, k, x, gamma=0.0),
        losses.nll_loss(mu_post, k, x),
        rtol=1e-4,
        atol=1e-4,
    )


def test_approach_bin_loss_definition(generator):
    T = 5
    bins = _unit(4, T, g=generator)
    a = _unit(4, g=generator)
    scores = torch.randn(4, T, generator=generator, dtype=torch.float64)
    want = torch.stack([sum((scores[i, t] - a[i] @ bins[i, t]) ** 2 for t in range(T)) for i in range(4)])
    torch.testing.assert_close(losses.approach_bin_loss(scores, a, bins, reduction="none"), want)
    perfect = (bins * a[:, None]).sum(-1)
    assert float(losses.approach_bin_loss(perfect, a, bins)) == 0.0
    with pytest.raises(ValueError, match="disagree"):
        losses.approach_bin_loss(scores[:, :3], a, bins)


def test_width_and_score_losses():
    torch.testing.assert_close(
        losses.width_loss(torch.tensor([0.02, 0.05]), torch.tensor([0.03, 0.01])), torch.tensor(0.025)
    )
    logits, target = torch.tensor([0.0, 2.0, -1.0]), torch.tensor([1.0, 0.0, 0.0])
    want = torch.tensor([math.log(2), math.log1p(math.exp(2)), math.log1p(math.exp(-1))]).mean()
    torch.testing.assert_close(losses.score_loss(logits, target), want)
    with pytest.raises(ValueError, match="reduction"):
        losses.width_loss(torch.ones(2), torch.ones(2), reduction="avg")


@pytest.mark.parametrize("q", [0.25, 0.5, 0.75, 0.9])
def test_the_width_quantile_loss_is_minimised_at_the_targets_quantile(q, generator):
    target = torch.rand(2001, generator=generator, dtype=torch.float64) * 0.08
    target = target**2 / 0.08  # skewed: its quantiles are far from its mean
    grid = torch.linspace(0.0, 0.08, 8001, dtype=torch.float64)  # 10 um steps
    loss = torch.stack([losses.width_loss(g.expand_as(target), target, quantile=q) for g in grid])
    best = float(grid[loss.argmin()])
    assert abs(best - np.quantile(target.numpy(), q, method="inverted_cdf")) < 2e-5
    # the closed form at one prediction: 2 (q E[d+] + (1 - q) E[d-]), d = target - pred
    p, d = 0.03, target - 0.03
    want = 2 * (q * d.clamp(min=0) + (1 - q) * (-d).clamp(min=0)).mean()
    torch.testing.assert_close(losses.width_loss(torch.full_like(target, p), target, quantile=q), want)
    if q == 0.5:  # the median: exactly L1
        assert torch.equal(
            losses.width_loss(grid[:5], target[:5], quantile=q), (grid[:5] - target[:5]).abs().mean()
        )
    with pytest.raises(ValueError, match="quantile"):
        losses.width_loss(target, target, quantile=1.0)
    from vmfcontact.objective import GraspObjective

    with pytest.raises(ValueError, match="width_quantile"):  # the config is refused before any step
        GraspObjective(width_quantile=1.5)


@pytest.mark.parametrize("point_reduction", ["mean", "sum"])
def test_chamfer_matches_kdtree_brute_force_with_ragged_masks(point_reduction, generator):
    B, P, Q = 6, 17, 23
    pred = torch.randn(B, P, 3, generator=generator) * 0.01 + 0.5  # tabletop coordinates, cm-size patches
    target = torch.randn(B, Q, 3, generator=generator) * 0.01 + 0.5
    pm = torch.rand(B, P, generator=generator) > 0.3
    tm = torch.rand(B, Q, generator=generator) > 0.3
    pm[0], tm[1] = False, False  # empty patches score 0
    got = losses.chamfer_distance(pred, target, pm, tm, point_reduction=point_reduction, chunk_elements=500)
    for b in range(B):
        p, q = pred[b][pm[b]].double().numpy(), target[b][tm[b]].double().numpy()
        if len(p) == 0 or len(q) == 0:
            assert float(got[b]) == 0.0
            continue
        d_pq = cKDTree(q).query(p)[0] ** 2
        d_qp = cKDTree(p).query(q)[0] ** 2
        want = (d_pq.mean() + d_qp.mean()) if point_reduction == "mean" else (d_pq.sum() + d_qp.sum())
        assert float(got[b]) == pytest.approx(want, rel=1e-4)
    assert float(losses.chamfer_distance(target, target).max()) == 0.0


def test_chamfer_gradients_and_bad_shapes(generator):
    pred = torch.randn(3, 8, 3, generator=generator, requires_grad=True)
    losses.chamfer_distance(pred, torch.randn(3, 5, 3, generator=generator)).sum().backward()
    assert torch.isfinite(pred.grad).all()
    assert pred.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="expected"):
        losses.chamfer_distance(torch.zeros(3, 8, 2), torch.zeros(3, 5, 3))


@pytest.mark.parametrize("point_reduction", ["mean", "sum"])
def test_chamfer_matches_reference_values_and_gradients(point_reduction, generator):
    """The no-autograd neighbour search + matched-pair recomputation equals the full-matrix reference:
    values and gradients within float rounding, with ragged masks, empty patches and chunking."""
    b, p, q = 9, 16, 24
    pred = (0.01 * torch.randn(b, p, 3, generator=generator) + 0.3).requires_grad_()
    target = 0.01 * torch.randn(b, q, 3, generator=generator) + 0.3
    pm = torch.rand(b, p, generator=generator) > 0.2
    tm = torch.rand(b, q, generator=generator) > 0.3
    tm[0] = False  # no real target point
    pm[1] = False  # no real pred point
    w = torch.rand(b, generator=generator)
    got = losses.chamfer_distance(pred, target, pm, tm, point_reduction, chunk_elements=3000)
    (g_got,) = torch.autograd.grad((got * w).sum(), pred)
    want = losses.chamfer_distance_reference(pred, target, pm, tm, point_reduction)
    (g_want,) = torch.autograd.grad((want * w).sum(), pred)
    torch.testing.assert_close(got, want, rtol=1e-6, atol=0)
    torch.testing.assert_close(g_got, g_want, rtol=1e-5, atol=1e-12)
    assert float(got[0]) == 0.0
    assert float(got[1]) == 0.0
    assert bool((got[2:] > 0).all())
    assert bool((g_got[1] == 0).all())
    assert bool((g_got[2] != 0).any())
