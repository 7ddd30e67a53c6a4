"""vMF math against independent oracles: mpmath at 50 digits, quadrature, SciPy, Monte Carlo, gradcheck."""

import math

import mpmath
import numpy as np
import pytest
import torch
from scipy import stats

from vmfcontact.distributions import VonMisesFisherPrior, vmf
from vmfcontact.geometry import orthonormal_basis

mpmath.mp.dps = 50
GRID = [0.0, 1e-12, 1e-9, 1e-6, 1e-4, 1e-3, 0.0499, 0.05, 0.3, 1.0, 3.0, 10.0, 88.0, 800.0, 1e3, 1e4, 1e5]


def _mp_log_c3(k: float) -> mpmath.mpf:
    k = mpmath.mpf(k)
    if k == 0:
        return -mpmath.log(4 * mpmath.pi)
    return mpmath.log(k) - mpmath.log(4 * mpmath.pi) - mpmath.log(mpmath.sinh(k))


def _mp_a3(k: float) -> mpmath.mpf:
    k = mpmath.mpf(k)
    return mpmath.mpf(0) if k == 0 else mpmath.coth(k) - 1 / k


def _unit(*shape: int, generator: torch.Generator, dtype=torch.float64) -> torch.Tensor:
    return torch.nn.functional.normalize(torch.randn(*shape, 3, generator=generator, dtype=dtype), dim=-1)


# ---------------------------------------------------------------------------------------- scalar functions


@pytest.mark.parametrize("dtype,rtol", [(torch.float64, 1e-12), (torch.float32, 2e-7)])
def test_special_functions_match_mpmath_on_grid(dtype, rtol):
    k = torch.tensor(GRID, dtype=dtype)
    got_c = vmf.log_normalizer(k).double().numpy()
    got_a = vmf.mean_resultant_length(k).double().numpy()
    got_h = vmf.entropy(k).double().numpy()
    for i, kk in enumerate(k.double().tolist()):  # the oracle sees exactly the value the function saw
        c, a = _mp_log_c3(kk), _mp_a3(kk)
        h = -c - mpmath.mpf(kk) * a
        assert got_c[i] == pytest.approx(float(c), rel=rtol, abs=0), f"log C3 at k={kk}"
        assert got_a[i] == pytest.approx(float(a), rel=rtol, abs=1e-300), f"A3 at k={kk}"
        assert got_h[i] == pytest.approx(float(h), rel=rtol, abs=rtol), f"entropy at k={kk}"


@pytest.mark.parametrize("k", [1e-6, 0.01, 0.7, 5.0, 60.0, 2000.0, 1e5])
def test_normalizer_is_the_inverse_of_the_brute_force_integral(k):
    # 1 / C3 = int_S2 exp(k mu.x) dx = 2 pi int_-1^1 exp(k t) dt; integrate exp(k (t - 1)) to stay finite.
    kk = mpmath.mpf(k)
    brk = [-1, max(-1, 1 - 50 / kk), 1]
    integral = mpmath.quad(lambda t: mpmath.exp(kk * (t - 1)), brk)
    log_inv_c3 = mpmath.log(2 * mpmath.pi * integral) + kk
    assert float(vmf.log_normalizer(torch.tensor(k, dtype=torch.float64))) == pytest.approx(
        -float(log_inv_c3), rel=1e-12
    )
    # and A3 is the mean cosine under that density
    mean_cos = mpmath.quad(lambda t: t * mpmath.exp(kk * (t - 1)), brk) / integral
    assert float(vmf.mean_resultant_length(torch.tensor(k, dtype=torch.float64))) == pytest.approx(
        float(mean_cos), rel=1e-10
    )


def test_limits():
    assert float(vmf.entropy(torch.tensor(0.0))) == pytest.approx(math.log(4 * math.pi), rel=1e-7)
    big = torch.tensor(1e5, dtype=torch.float64)
    assert float(vmf.entropy(big)) == pytest.approx(math.log(2 * math.pi * math.e / 1e5), abs=1e-4)
    assert float(vmf.mean_resultant_length(big)) == pytest.approx(1 - 1e-5, rel=1e-12)


@pytest.mark.parametrize("k", [1e-3, 0.5, 4.0, 100.0, 1e4])
def test_entropy_and_log_prob_match_scipy(k, generator):
    mu = _unit(generator=generator)
    x = _unit(50, generator=generator)
    dist = stats.vonmises_fisher(mu.numpy(), k)
    assert float(vmf.entropy(torch.tensor(k, dtype=torch.float64))) == pytest.approx(
        dist.entropy(), rel=1e-9, abs=1e-9
    )
    got = vmf.log_prob(x, mu, torch.tensor(k, dtype=torch.float64)).numpy()
    np.testing.assert_allclose(got, dist.logpdf(x.numpy()), rtol=1e-9, atol=1e-9)


# --------------------------------------------------------------------------------------------- sampling


@pytest.mark.parametrize("k", [1e-12, 0.5, 5.0, 300.0, 1e5])
def test_sampling_matches_scipy_and_the_exact_cosine_law(k, generator):
    mu = _unit(generator=generator)
    n = 20000
    x = vmf.sample(mu, torch.tensor(k, dtype=torch.float64), n, generator=generator)
    assert x.shape == (n, 3)
    torch.testing.assert_close(x.norm(dim=-1), torch.ones(n, dtype=torch.float64))
    w = (x @ mu).numpy()
    # exact CDF of w = mu.x: F(w) = (e^{k (w - 1)} - e^{-2k}) / (1 - e^{-2k}); uniform as k -> 0
    if k < 1e-6:
        cdf = lambda t: (t + 1) / 2  # noqa: E731
    else:
        cdf = lambda t: (np.exp(k * (t - 1)) - np.exp(-2 * k)) / (-np.expm1(-2 * k))  # noqa: E731
    assert stats.kstest(w, cdf).pvalue > 1e-3
    # scipy's independent sampler (k >= 1e-12 is what scipy supports reliably)
    ref = (
        stats.vonmises_fisher(mu.numpy(), max(k, 1e-3)).rvs(n, random_state=np.random.default_rng(0))
        @ mu.numpy()
    )
    if k >= 1e-3:
        assert stats.ks_2samp(w, ref).pvalue > 1e-3
    # mean resultant: E[x] = A3(k) mu, within 5 standard errors
    mean = x.mean(0)
    a3 = float(vmf.mean_resultant_length(torch.tensor(k, dtype=torch.float64)))
    assert float((mean - a3 * mu).norm()) < 5 * math.sqrt(3 / n)
    # azimuth uniform about mu
    e1, e2 = orthonormal_basis(mu)
    phi = torch.atan2(x @ e2, x @ e1).numpy()
    if k < 1e4:  # at 1e5 the tangential part is ~3e-3 and still uniform, but keep the test well-posed
        assert stats.kstest(phi, stats.uniform(-math.pi, 2 * math.pi).cdf).pvalue > 1e-3


def test_sampling_broadcasts_and_is_reproducible():
    mu = torch.nn.functional.normalize(torch.randn(4, 1, 3), dim=-1)
    kappa = torch.tensor([1.0, 10.0, 100.0])
    a = vmf.sample(mu, kappa, 7, generator=torch.Generator().manual_seed(3))
    b = vmf.sample(mu, kappa, 7, generator=torch.Generator().manual_seed(3))
    assert a.shape == (7, 4, 3, 3)
    assert a.dtype == torch.float32
    assert torch.equal(a, b)


# ------------------------------------------------------------------------------- expected log-likelihood


@pytest.mark.parametrize("kappa,kappa_post", [(5.0, 2.0), (50.0, 400.0), (1e-4, 3.0), (2.0, 1e-9)])
def test_expected_log_likelihood_matches_monte_carlo(kappa, kappa_post, generator):
    x, mu_post = _unit(generator=generator), _unit(generator=generator)
    n = 200000
    mus = stats.vonmises_fisher(mu_post.numpy(), max(kappa_post, 1e-6)).rvs(
        n, random_state=np.random.default_rng(1)
    )
    # log vMF(x | mu, k) is symmetric in (x, mu): evaluate with scipy's own normaliser
    values = stats.vonmises_fisher(x.numpy(), kappa).logpdf(mus)
    mc, se = values.mean(), values.std() / math.sqrt(n)
    got = float(vmf.expected_log_likelihood(x, mu_post, torch.tensor(kappa_post), torch.tensor(kappa)))
    assert abs(got - mc) < 5 * se + 1e-9


# ------------------------------------------------------------------------------------------- gradients


@pytest.mark.parametrize("k0", [1e-7, 2e-3, 0.2, 3.0, 40.0, 700.0])
def test_gradcheck_float64(k0, generator):
    k = torch.tensor([k0, 1.5 * k0], dtype=torch.float64, requires_grad=True)
    # below ~1e-4 log C3 and H change by less than float64 resolves; their derivatives are checked
    # against closed forms on the whole grid in test_derivatives_match_closed_forms
    funcs = (
        (vmf.mean_resultant_length,)
        if k0 < 1e-4
        else (vmf.log_normalizer, vmf.mean_resultant_length, vmf.entropy)
    )
    for f in funcs:
        assert torch.autograd.gradcheck(f, (k,), eps=min(1e-6, 1e-2 * k0), atol=1e-8, rtol=1e-6)
    k = k.detach().clamp_min(1e-3).requires_grad_()  # eps below perturbs k too: keep it positive
    x = _unit(2, generator=generator).requires_grad_()
    mu = _unit(2, generator=generator).requires_grad_()
    kp = torch.tensor([2.0, 30.0], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda a, b, c: vmf.log_prob(a, b, c), (x, mu, k), atol=1e-7)
    assert torch.autograd.gradcheck(vmf.expected_log_likelihood, (x, mu, kp, k), atol=1e-7)
    m = torch.tensor([0.5, 9.0], dtype=torch.float64, requires_grad=True)
    for exact in (True, False):
        assert torch.autograd.gradcheck(
            lambda a, b, c, d: vmf.posterior_update(a, b, c, d, exact=exact), (mu, k, x, m), atol=1e-7
        )


def test_derivatives_match_closed_forms():
    # d log C3 / dk = -A3(k);  dA3/dk = 1/k^2 - 1/sinh^2 k;  dH/dk = -k dA3/dk
    k = torch.tensor(GRID, dtype=torch.float64, requires_grad=True)
    (g_c,) = torch.autograd.grad(vmf.log_normalizer(k).sum(), k)
    (g_a,) = torch.autograd.grad(vmf.mean_resultant_length(k).sum(), k)
    (g_h,) = torch.autograd.grad(vmf.entropy(k).sum(), k)
    for i, kk in enumerate(GRID):
        a = _mp_a3(kk)
        da = mpmath.mpf(1) / 3 if kk == 0 else 1 / mpmath.mpf(kk) ** 2 - 1 / mpmath.sinh(mpmath.mpf(kk)) ** 2
        assert float(g_c[i]) == pytest.approx(-float(a), rel=1e-9, abs=1e-300), f"k={kk}"
        assert float(g_a[i]) == pytest.approx(float(da), rel=1e-6, abs=1e-14), f"k={kk}"
        assert float(g_h[i]) == pytest.approx(-kk * float(da), rel=1e-6, abs=1e-14), f"k={kk}"


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_values_and_gradients_finite_on_the_whole_grid(dtype, generator):
    k = torch.tensor(GRID, dtype=dtype, requires_grad=True)
    x = _unit(len(GRID), generator=generator, dtype=dtype)
    mu = _unit(len(GRID), generator=generator, dtype=dtype).requires_grad_()
    outs = {
        "log_normalizer": vmf.log_normalizer(k),
        "A3": vmf.mean_resultant_length(k),
        "entropy": vmf.entropy(k),
        "log_prob": vmf.log_prob(x, mu, k),
        "ell": vmf.expected_log_likelihood(x, mu, k, k),
        "posterior": vmf.posterior_update(x, k, mu, k)[1] + vmf.posterior_update(x, k, mu, k)[0].sum(-1),
        "paper_posterior": vmf.posterior_update(x, k, mu, k, exact=False)[0].sum(-1),
    }
    for name, y in outs.items():
        assert y.dtype == dtype, name
        assert torch.isfinite(y).all(), name
        gk, gmu = torch.autograd.grad(y.sum(), (k, mu), allow_unused=True)
        for g in (gk, gmu):
            assert g is None or torch.isfinite(g).all(), f"gradient of {name}"
    # float32 agrees with float64 (both are evaluated in float64 internally)
    k64 = k.detach().double()
    torch.testing.assert_close(vmf.entropy(k.detach()).double(), vmf.entropy(k64).to(dtype).double())


def test_log_prob_is_stable_at_large_concentration_in_float32():
    # naive log C3 + k mu.x in float32 has errors ~1e-2 at k = 1e5; here only input rounding remains
    mu = torch.tensor([0.0, 0.0, 1.0])
    x = torch.nn.functional.normalize(torch.tensor([1e-3, 0.0, 1.0]), dim=-1)
    got = float(vmf.log_prob(x, mu, torch.tensor(1e5)))
    cos = mpmath.mpf(float(x.double() @ mu.double()))
    want = _mp_log_c3(1e5) + 1e5 * cos
    assert got == pytest.approx(float(want), rel=1e-6)


# ------------------------------------------------------------------------------------- posterior update


def test_posterior_updates_agree_for_parallel_directions(generator):
    mu0 = _unit(10, generator=generator)
    k0 = torch.rand(10, generator=generator, dtype=torch.float64) * 5
    m = torch.rand(10, generator=generator, dtype=torch.float64) * 50
    a_mu, a_k = vmf.posterior_update(mu0, k0, mu0, m, exact=True)
    b_mu, b_k = vmf.posterior_update(mu0, k0, mu0, m, exact=False)
    torch.testing.assert_close(a_mu, b_mu)
    torch.testing.assert_close(a_k, b_k)
    torch.testing.assert_close(a_k, k0 + m)


def test_exact_and_paper_posterior_updates_differ(generator):
    mu0, mu = _unit(1000, generator=generator), _unit(1000, generator=generator)
    k0 = torch.rand(1000, generator=generator, dtype=torch.float64) * 5
    m = torch.rand(1000, generator=generator, dtype=torch.float64) * 50
    e_mu, e_k = vmf.posterior_update(mu0, k0, mu, m, exact=True)
    p_mu, p_k = vmf.posterior_update(mu0, k0, mu, m, exact=False)
    torch.testing.assert_close(e_mu.norm(dim=-1), torch.ones(1000, dtype=torch.float64))
    assert (p_mu.norm(dim=-1) < 1 - 1e-6).float().mean() > 0.99  # not unit unless parallel
    torch.testing.assert_close(e_k.unsqueeze(-1) * e_mu, p_k.unsqueeze(-1) * p_mu)  # same natural parameter
    gap = p_k - e_k
    assert (gap >= -1e-12).all()
    assert (gap <= 2 * torch.minimum(k0, m) + 1e-12).all()
    assert gap.max() > 0.5  # and they really differ
    # antiparallel evidence: exact concentration is |k0 - m|
    _, anti = vmf.posterior_update(mu0, k0, -mu0, m)
    torch.testing.assert_close(anti, (k0 - m).abs())


def test_exact_update_is_bayes_rule(generator):
    # prior vMF(mu0, k0) times likelihood exp(m mu_c . mu) is proportional to vMF(mu_post, k_post)
    mu0, mu_c = _unit(generator=generator), _unit(generator=generator)
    k0, m = torch.tensor(1.0, dtype=torch.float64), torch.tensor(7.5, dtype=torch.float64)
    mu_post, k_post = vmf.posterior_update(mu0, k0, mu_c, m)
    cand = _unit(500, generator=generator)
    log_unnorm = vmf.log_prob(cand, mu0, k0) + m * (cand @ mu_c)
    diff = log_unnorm - vmf.log_prob(cand, mu_post, k_post)
    assert float(diff.std()) < 1e-10


def test_empty_posterior_falls_back_to_prior_direction():
    mu0 = torch.tensor([0.0, 0.0, 1.0])
    mu_post, k_post = vmf.posterior_update(mu0, torch.tensor(0.0), mu0, torch.tensor(0.0))
    assert torch.equal(mu_post, mu0)
    assert float(k_post) == 0.0
    mu_post, k_post = vmf.posterior_update(mu0, torch.tensor(0.0), mu0, torch.tensor(0.0), exact=False)
    assert torch.equal(mu_post, mu0)
    assert float(k_post) == 0.0


def test_natpn_interfaces_delegate(generator):
    mu0, mu, x = _unit(5, generator=generator), _unit(5, generator=generator), _unit(5, generator=generator)
    m = torch.rand(5, generator=generator, dtype=torch.float64) * 10
    kappa = torch.rand(5, generator=generator, dtype=torch.float64) * 10
    post = VonMisesFisherPrior(mu0, 1.0).update(mu, m)
    mu_post, k_post = vmf.posterior_update(mu0, torch.ones(5, dtype=torch.float64), mu, m)
    torch.testing.assert_close(
        post.expected_log_likelihood(x, kappa), vmf.expected_log_likelihood(x, mu_post, k_post, kappa)
    )
    torch.testing.assert_close(post.entropy(), vmf.entropy(k_post))
    assert post.sample(3).shape == (3, 5, 3)


# ------------------------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "call,name",
    [
        (lambda: vmf.log_normalizer(torch.tensor([1.0, -0.5])), "kappa"),
        (lambda: vmf.entropy(torch.tensor([float("nan")])), "kappa"),
        (lambda: vmf.log_prob(torch.ones(4, 3), torch.ones(5, 3), torch.ones(4)), "shapes do not broadcast"),
        (lambda: vmf.log_prob(torch.ones(4, 2), torch.ones(4, 3), torch.ones(4)), "x must have shape"),
        (
            lambda: vmf.log_prob(torch.full((4, 3), float("inf")), torch.ones(4, 3), torch.ones(4)),
            "x contains",
        ),
        (lambda: vmf.expected_log_likelihood(torch.ones(3), torch.ones(3), -1.0, 1.0), "kappa_post"),
        (lambda: vmf.posterior_update(torch.ones(3), 1.0, torch.ones(3), torch.tensor(-2.0)), "evidence"),
        (lambda: vmf.sample(torch.ones(2, 3), torch.ones(3), 4), "shapes do not broadcast"),
    ],
)
def test_bad_input_raises_value_error_naming_the_argument(call, name):
    with pytest.raises(ValueError, match=name):
        call()


def test_orthonormal_basis_everywhere(generator):
    n = torch.cat(
        [_unit(1000, generator=generator), torch.tensor([[0, 0, 1.0], [0, 0, -1.0], [1.0, 0, 0]]).double()]
    )
    e1, e2 = orthonormal_basis(n)
    frame = torch.stack([e1, e2, n], dim=-1)
    eye = torch.eye(3, dtype=torch.float64).expand_as(frame)
    torch.testing.assert_close(frame.transpose(-1, -2) @ frame, eye)
    torch.testing.assert_close(torch.linalg.det(frame), torch.ones(len(n), dtype=torch.float64))


def test_helper_axis_basis_is_orthonormal_and_keeps_the_labels_convention():
    import numpy as np

    from vmfcontact.geometry import helper_axis_basis

    rng = np.random.default_rng(0)
    d = rng.normal(size=(1000, 3))
    d = np.concatenate([d / np.linalg.norm(d, axis=1, keepdims=True), [[0, 0, 1.0], [0, 0, -1.0]]])
    e1, e2 = helper_axis_basis(d)
    frame = np.stack([e1, e2, d], axis=-1)
    np.testing.assert_allclose(
        np.swapaxes(frame, 1, 2) @ frame, np.broadcast_to(np.eye(3), frame.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(frame), 1.0, atol=1e-12)  # right-handed (e1, e2, d)
    # the convention the stored labels were drawn with: d x z, or d x x near vertical (hand-computed)
    e1, e2 = helper_axis_basis(np.array([[1.0, 0, 0], [0, 0, 1.0]]))
    np.testing.assert_array_equal(e1, [[0, -1.0, 0], [0, 1.0, 0]])
    np.testing.assert_array_equal(e2, [[0, 0, -1.0], [-1.0, 0, 0]])


def test_predictive_circular_variance_matches_monte_carlo_and_limits():
    """1 - A3(k) A3(k') against sampling mu' ~ vMF(mu, k') then x ~ vMF(mu', k)."""
    g = torch.Generator().manual_seed(0)
    mu = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
    for k, kp in [(2.0, 5.0), (20.0, 3.0), (50.0, 50.0)]:
        mu_post = vmf.sample(mu, kp, 200_000, generator=g)  # (n, 3)
        x = vmf.sample(mu_post, k, 1, generator=g)[0]  # one draw per posterior mean
        mc = 1 - x.mean(0).norm()  # standard error < 2e-3
        assert float(vmf.predictive_circular_variance(k, kp)) == pytest.approx(float(mc), abs=6e-3)
    # limits: one side certain -> the other's circular variance; either uniform -> 1; both large -> 1/k + 1/k'
    big = torch.tensor(1e300, dtype=torch.float64)
    k = torch.tensor([0.5, 3.0, 40.0], dtype=torch.float64)
    torch.testing.assert_close(vmf.predictive_circular_variance(k, big), 1 - vmf.mean_resultant_length(k))
    assert float(vmf.predictive_circular_variance(torch.tensor(0.0), torch.tensor(10.0))) == pytest.approx(
        1.0
    )
    v = vmf.predictive_circular_variance(
        torch.tensor(1e4, dtype=torch.float64), torch.tensor(3e6, dtype=torch.float64)
    )
    assert float(v) == pytest.approx(1e-4 + 1 / 3e6, rel=1e-3)
