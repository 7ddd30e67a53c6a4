"""The density flow: exact eval log-density against normflows' own exact 2-D path and a quadrature of
the density; the stochastic training estimator agrees in expectation; evidence clamp and budgets.
Estimators and families: the truncated series against its remainder bound and normflows' unbiased mean,
every family's density against a brute-force Jacobian and a 2-D quadrature, every conf/flow option
deterministic in eval mode inside the whole model."""

import math
from pathlib import Path

import hydra
import normflows as nf
import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir

from vmfcontact import CONF_DIR
from vmfcontact.distributions.vmf import posterior_update
from vmfcontact.nn.flow import (
    BUDGETS,
    FAMILIES,
    MAX_LOG_EVIDENCE,
    DensityFlow,
    Whitening,
    _logabsdet,
    probe_vectors,
    residual_log_det_exact,
    residual_log_det_series,
    straight_through_clamp,
)

ROOT = Path(__file__).resolve().parents[1]
FLOW_OPTIONS = sorted(p.stem for p in (Path(CONF_DIR) / "flow").glob("*.yaml"))


def _trained_flow(latent_dim, in_dim=6, steps=30, seed=0, **kwargs):
    torch.manual_seed(seed)
    np.random.seed(seed)  # normflows draws its power-series lengths with numpy
    flow = DensityFlow(in_dim=in_dim, latent_dim=latent_dim, num_blocks=2, hidden_dim=16, n_modes=3, **kwargs)
    opt = torch.optim.Adam(flow.parameters(), lr=1e-2)
    x = torch.randn(256, in_dim) @ torch.randn(in_dim, in_dim) + 1.0
    for _ in range(steps):  # make the blocks non-trivial (they start as the identity)
        opt.zero_grad()
        flow.loss(x).backward()
        opt.step()
        flow.update_lipschitz(5)
    return flow.eval(), x


def test_exact_log_prob_matches_normflows_brute_force_in_2d():
    flow, x = _trained_flow(latent_dim=2)
    u = flow.latent(x[:64])
    with torch.no_grad():
        ours = flow.latent_log_prob(u, "exact")
        theirs = flow.flow.log_prob(u)  # normflows computes 2-D Jacobians exactly in eval mode
    torch.testing.assert_close(ours, theirs, rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize(
    "family,half,n",
    [("residual", 9, 301), ("coupling", 10, 201), ("autoregressive", 10, 201), ("radial", 10, 201)],
)
def test_density_integrates_to_one_in_2d(family, half, n):
    flow, _ = _trained_flow(latent_dim=2, family=family)
    g = torch.linspace(-half, half, n)
    grid = torch.stack(torch.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    with torch.no_grad():
        dens = flow.latent_log_prob(grid).exp()
    cell = float(g[1] - g[0]) ** 2
    assert float(dens.sum()) * cell == pytest.approx(1.0, abs=1e-2)


def test_eval_is_deterministic_and_training_estimator_is_unbiased():
    flow, x = _trained_flow(latent_dim=4)
    with torch.no_grad():
        a, b = flow.log_prob(x[:32]), flow.log_prob(x[:32])
    assert torch.equal(a, b)
    u = flow.latent(x[:32]).detach()
    flow.flow.train()  # stochastic power-series estimator of normflows
    draws = torch.stack([flow.flow.log_prob(u).detach() for _ in range(400)])
    se = draws.std(0) / math.sqrt(len(draws))
    gap = (draws.mean(0) - flow.latent_log_prob(u).detach()).abs()
    assert (gap <= 5 * se + 1e-3).all(), (gap / se).max()


def test_log_prob_gradients_flow_in_training():
    flow = DensityFlow(
        in_dim=6,
        latent_dim=4,
        num_blocks=1,
        hidden_dim=8,
        n_modes=2,
        detach_input=False,
        evidence_gradient=True,
    )
    x = torch.randn(32, 6, requires_grad=True)
    flow.loss(x).backward()
    assert torch.isfinite(x.grad).all()
    assert x.grad.abs().sum() > 0
    assert all(p.grad is not None for p in flow.parameters() if p.requires_grad)


def test_residual_training_gradients_are_per_row():
    """Training mode, residual family: a row's log-density has gradients from that row alone, for any
    per-row weights (the evidence enters the Bayesian loss weighted per contact, 0 where unmatched).
    normflows' memory-saving estimator (``reduce_memory=True``) scaled the log-det gradient of every row
    by the weight of row 0, so with all weight on row 0 its gradients were the sum over every row."""
    flow, _ = _trained_flow(None, in_dim=4, steps=10)
    flow.train()
    torch.manual_seed(3)
    x = torch.randn(16, 4)
    other = torch.cat([x[:1], 3 * torch.randn(15, 4)])  # the same row 0, other rows elsewhere
    weight = torch.zeros(16)
    weight[0] = 1.0

    def grads(u):
        flow.zero_grad()
        np.random.seed(1)  # the power-series lengths
        torch.manual_seed(1)  # the probes: the same for row 0 at the same batch shape
        u = u.clone().requires_grad_(True)
        (flow.flow.log_prob(u) * weight).sum().backward()
        return u.grad, {n: p.grad.clone() for n, p in flow.flow.named_parameters() if p.grad is not None}

    gx, gp = grads(x)
    ox, op = grads(other)
    assert torch.equal(gx[1:], torch.zeros(15, 4)) and torch.equal(ox[1:], torch.zeros(15, 4))
    torch.testing.assert_close(gx[0], ox[0])
    assert set(gp) == set(op) and any("iresblock" in n and gp[n].abs().sum() > 0 for n in gp)
    for n in gp:
        torch.testing.assert_close(gp[n], op[n], msg=n)


def test_evidence_without_the_log_det_gradient_keeps_the_value_and_drops_only_that_gradient():
    """``evidence_log_det_gradient=False``: the training log-density is normflows' (same draws, same value),
    and its gradient is the exact log-density's minus the residual blocks' exact log-dets' (the base density
    and the affine layers only), for the input and every parameter."""
    args = dict(detach_input=False, evidence_gradient=True)
    full, _ = _trained_flow(None, in_dim=4, steps=10, **args)
    part = DensityFlow(
        in_dim=4,
        latent_dim=None,
        num_blocks=2,
        hidden_dim=16,
        n_modes=3,
        **args,
        evidence_log_det_gradient=False,
    )
    part.load_state_dict(full.state_dict())
    full.train(), part.train()
    torch.manual_seed(3)
    x = torch.randn(16, 4)
    weight = torch.rand(16)

    def grads(loss_of):
        part.zero_grad()
        xi = x.clone().requires_grad_(True)
        (loss_of(xi) * weight).sum().backward()
        return xi.grad, {n: p.grad.clone() for n, p in part.named_parameters() if p.grad is not None}

    def seeded(flow, xi):
        np.random.seed(1)
        torch.manual_seed(1)
        return flow.log_prob(xi)

    def oracle(xi):  # exact log-density minus the residual blocks' exact log-dets, on part's parameters
        u = part.latent(xi)
        z, volume = u, 0.0
        for layer in reversed(part.flow.flows):
            if isinstance(layer, nf.flows.Residual):
                z_next, log_det = residual_log_det_exact(layer.iresblock.nnet, z)
                volume = volume + log_det
            else:
                z_next = layer.inverse(z)[0]
            z = z_next
        return part.latent_log_prob(u, "exact") - volume

    torch.testing.assert_close(seeded(part, x), seeded(full, x).detach(), rtol=0, atol=0)
    gx, gp = grads(lambda xi: seeded(part, xi))
    ox, op = grads(oracle)
    torch.testing.assert_close(gx, ox)
    assert set(gp) == set(op) and any("iresblock" in n and gp[n].abs().sum() > 0 for n in gp)
    for n in gp:
        torch.testing.assert_close(gp[n], op[n], msg=n)
    # and it is not the full gradient (the blocks' log-dets do carry one)
    fx = grads(lambda xi: part.latent_log_prob(part.latent(xi), "exact"))[0]
    assert (fx - gx).abs().max() > 1e-3 * fx.abs().max()
    # the density fit keeps the full gradient
    part.zero_grad()
    part.density_loss(x.requires_grad_(True)).backward()
    assert x.grad is None and any(p.grad is not None and p.grad.abs().sum() > 0 for p in part.parameters())
    for bad in (dict(detach_input=True), dict(detach_loss_input=False), dict(family="coupling")):
        with pytest.raises(ValueError, match="evidence_log_det_gradient"):
            DensityFlow(in_dim=4, latent_dim=None, **{**args, **bad}, evidence_log_det_gradient=False)


def test_input_gradient_scale_scales_the_encoder_gradient_only():
    """``input_gradient_scale``: the same log-densities, the features' gradient times the factor, the flow's
    parameter gradients unchanged; outside ``(0, 1]`` refused."""
    args = dict(in_dim=6, latent_dim=4, num_blocks=1, hidden_dim=8, n_modes=2, detach_input=False)
    full = DensityFlow(**args, family="coupling")
    part = DensityFlow(**args, family="coupling", input_gradient_scale=0.25)
    part.load_state_dict(full.state_dict())
    x = torch.randn(32, 6)
    out = []
    for flow in (full, part):
        xi = x.clone().requires_grad_(True)
        lp = flow.log_prob(xi)
        lp[:5].sum().backward()
        out.append((lp.detach(), xi.grad, [p.grad.clone() for p in flow.parameters() if p.grad is not None]))
    torch.testing.assert_close(out[1][0], out[0][0], rtol=0, atol=0)
    torch.testing.assert_close(out[1][1], 0.25 * out[0][1])
    assert out[0][1].abs().max() > 0 and len(out[0][2]) == len(out[1][2]) > 0
    for a, b in zip(out[0][2], out[1][2]):
        torch.testing.assert_close(a, b)
    for bad in (0.0, 1.5):
        with pytest.raises(ValueError, match="input_gradient_scale"):
            DensityFlow(**args, input_gradient_scale=bad)


def test_latent_noise_is_isotropic_in_training_only_and_keeps_the_gradient():
    """``latent_noise``: in training mode the latent is the clean one plus N(0, σ² I) noise (fresh each
    call), the features' gradient unchanged; in eval mode no noise; a negative σ refused."""
    torch.manual_seed(0)
    args = dict(in_dim=6, latent_dim=4, num_blocks=1, hidden_dim=8, n_modes=2, family="coupling")
    clean = DensityFlow(**args, detach_input=False)
    noisy = DensityFlow(**args, detach_input=False, latent_noise=0.2)
    noisy.load_state_dict(clean.state_dict())
    x = torch.randn(20000, 6) @ torch.randn(6, 6)
    xi = x.clone().requires_grad_(True)
    diff = noisy.latent(xi) - clean.latent(x)
    cov = torch.cov(diff.detach().T)
    torch.testing.assert_close(cov, 0.04 * torch.eye(4), atol=3e-3, rtol=0)
    assert diff.detach().mean(0).abs().max() < 0.01
    again = noisy.latent(x) - clean.latent(x)
    assert (again - diff.detach()).abs().mean() > 0.1  # fresh noise each call
    w = torch.randn(4)
    (noisy.latent(xi) @ w).sum().backward()
    xc = x.clone().requires_grad_(True)
    (clean.latent(xc) @ w).sum().backward()
    torch.testing.assert_close(xi.grad, xc.grad)
    noisy.eval(), clean.eval()
    torch.testing.assert_close(noisy.latent(x), clean.latent(x), rtol=0, atol=0)
    torch.testing.assert_close(noisy.log_prob(x), clean.log_prob(x), rtol=0, atol=0)
    with pytest.raises(ValueError, match="latent_noise"):
        DensityFlow(**args, latent_noise=-0.1)


def test_latent_noise_bounds_the_fit_of_rank_deficient_features():
    """Features on a line (x2 = x1): the likelihood of a flow fitted to them has no maximum, and the fit's
    NLL falls below any bound. With noise σ the fit is a cross-entropy of ``u + σ ε``, at least that
    variable's entropy ``0.5 log(2 π e (2 + σ²)) + 0.5 log(2 π e σ²)`` (closed form: batch-normalised, the
    two coordinates are one unit-variance variable, 2 + σ² along the line, σ² across)."""
    sigma = 0.2
    bound = 0.5 * math.log(2 * math.pi * math.e * (2 + sigma**2)) + 0.5 * math.log(
        2 * math.pi * math.e * sigma**2
    )
    nll = {}
    for noise in (0.0, sigma):
        torch.manual_seed(0)
        flow = DensityFlow(
            in_dim=2,
            latent_dim=None,
            num_blocks=2,
            hidden_dim=16,
            n_modes=2,
            family="autoregressive",
            latent_noise=noise,
        )
        opt = torch.optim.Adam(flow.parameters(), lr=2e-2)
        for _ in range(300):
            z = torch.randn(512, 1)
            loss = flow.loss(torch.cat([z, z], 1))
            opt.zero_grad()
            loss.backward()
            opt.step()
        z = torch.randn(8192, 1)  # held-out features, the fit's own (training-mode) loss
        with torch.no_grad():
            nll[noise] = flow.loss(torch.cat([z, z], 1)).item()
    assert nll[sigma] > bound - 0.1, (nll, bound)
    assert nll[0.0] < bound - 1.0, (nll, bound)


def test_whitening_against_numpy_in_training_and_eval_mode():
    """Training mode: ``L^-1 (x - mean)`` with the batch's mean and (biased) covariance, L its Cholesky factor
    with the ``eps`` ridge, so the batch comes out with identity covariance; the running estimates move by
    ``momentum`` (unbiased covariance); eval mode uses them (NumPy, float64, as the oracle)."""
    torch.manual_seed(0)
    x = (torch.randn(500, 5) @ torch.randn(5, 5) + torch.arange(5.0)).double()
    w = Whitening(5, eps=1e-6, momentum=0.25).double()
    u = w(x)
    xn = x.numpy()
    mean, cov = xn.mean(0), np.cov(xn.T, bias=True)
    chol = np.linalg.cholesky(cov + 1e-6 * np.trace(cov) / 5 * np.eye(5))
    np.testing.assert_allclose(u.detach().numpy(), np.linalg.solve(chol, (xn - mean).T).T, atol=1e-9)
    np.testing.assert_allclose(np.cov(u.detach().numpy().T, bias=True), np.eye(5), atol=1e-4)
    np.testing.assert_allclose(w.running_mean.numpy(), 0.25 * mean, atol=1e-12)
    np.testing.assert_allclose(w.running_cov.numpy(), 0.75 * np.eye(5) + 0.25 * np.cov(xn.T), atol=1e-12)
    w.eval()
    y = torch.randn(7, 5).double()
    rc, rm = w.running_cov.numpy(), w.running_mean.numpy()
    chol = np.linalg.cholesky(rc + 1e-6 * np.trace(rc) / 5 * np.eye(5))
    np.testing.assert_allclose(w(y).numpy(), np.linalg.solve(chol, (y.numpy() - rm).T).T, atol=1e-9)
    with pytest.raises(ValueError, match="rows"):
        w(torch.randn(7, 4).double())
    with pytest.raises(ValueError, match="2 rows"):
        w.train()(torch.randn(1, 5).double())
    with pytest.raises(ValueError, match="eps"):
        Whitening(5, eps=0.0)
    with pytest.raises(ValueError, match="normalization"):
        DensityFlow(in_dim=4, latent_dim=None, normalization="layer")


def test_whitening_makes_the_latent_blind_to_a_collapse():
    """Features ``(z1, z1 + s z2)`` collapse onto a line as s -> 0. Batch norm keeps that collapse (its two
    coordinates become equal), so a flow's density of them can grow without bound; the whitened latent is the
    same for every s (Cholesky whitening is invariant under lower-triangular maps of the features), and every
    row's Mahalanobis norm is the same under any invertible affine map of the features."""
    torch.manual_seed(0)
    z = torch.randn(2000, 2, dtype=torch.float64)

    def features(s):
        return torch.stack([z[:, 0], z[:, 0] + s * z[:, 1]], 1)

    whiten = Whitening(2, eps=1e-12).double()
    batch = torch.nn.BatchNorm1d(2, affine=False).double()
    torch.testing.assert_close(whiten(features(1e-1)), whiten(features(1e-3)), atol=1e-5, rtol=0)
    u = batch(features(1e-3))
    assert (u[:, 0] - u[:, 1]).abs().max() < 1e-2  # batch norm: still on a line
    x = torch.randn(300, 4, dtype=torch.float64)
    a = torch.randn(4, 4, dtype=torch.float64) + 3 * torch.eye(4, dtype=torch.float64)
    w4 = Whitening(4, eps=1e-12).double()
    torch.testing.assert_close(w4(x @ a + 5.0).norm(dim=1), w4(x).norm(dim=1), atol=1e-6, rtol=0)


def test_whitened_density_loss_leaves_the_running_estimates_alone():
    """The density fit's second pass (detached features) uses the batch statistics without moving the
    running mean and covariance, as with batch norm."""
    flow = DensityFlow(
        in_dim=6, latent_dim=None, num_blocks=1, hidden_dim=8, n_modes=2, detach_input=False,
        normalization="whiten", evidence_gradient=True,
    )  # fmt: skip
    x = torch.randn(64, 6) @ torch.randn(6, 6)
    log_prob = flow.log_prob(x)
    once = flow.norm.running_mean.clone(), flow.norm.running_cov.clone()
    flow.density_loss(x, log_prob)
    torch.testing.assert_close(flow.norm.running_mean, once[0], rtol=0, atol=0)
    torch.testing.assert_close(flow.norm.running_cov, once[1], rtol=0, atol=0)
    assert flow.norm.momentum == 0.1 and not torch.equal(once[1], torch.eye(6))
    state = flow.state_dict()
    assert {"norm.running_mean", "norm.running_cov"} <= set(state)
    again = DensityFlow(
        in_dim=6, latent_dim=None, num_blocks=1, hidden_dim=8, n_modes=2, normalization="whiten"
    )
    again.load_state_dict(state)
    with torch.no_grad():
        torch.testing.assert_close(again.eval().latent(x), flow.eval().latent(x))


def test_density_loss_reaches_the_flow_not_the_encoder():
    # detach_input=False (the paper configuration): the evidence reshapes the encoder, the KL term must not
    args = dict(in_dim=6, latent_dim=4, num_blocks=1, hidden_dim=8, n_modes=2, detach_input=False)
    flow = DensityFlow(**args, evidence_gradient=True)
    x = torch.randn(32, 6, requires_grad=True)
    log_prob = flow.log_prob(x)
    once = flow.norm.running_mean.clone(), flow.norm.running_var.clone()
    flow.density_loss(x, log_prob).backward()
    assert x.grad is None
    # the second pass leaves the running statistics where the first put them (and restores the momentum)
    torch.testing.assert_close(flow.norm.running_mean, once[0], rtol=0, atol=0)
    torch.testing.assert_close(flow.norm.running_var, once[1], rtol=0, atol=0)
    assert flow.norm.momentum == 0.1 and not torch.equal(once[0], torch.zeros(4))
    assert all(
        p.grad is not None and p.grad.abs().sum() > 0 for p in flow.flow.parameters() if p.requires_grad
    )
    flow.evidence_from_log_prob(log_prob).sum().backward()
    assert x.grad is not None and x.grad.abs().sum() > 0
    flow.eval()  # deterministic log-det: the detached pass has the value of the shared one
    with torch.no_grad():
        torch.testing.assert_close(flow.density_loss(x, None), -flow.log_prob(x).mean())
    shared = DensityFlow(**args, detach_loss_input=False)
    y = torch.randn(32, 6, requires_grad=True)
    shared.density_loss(y, shared.log_prob(y)).backward()
    assert y.grad is not None and y.grad.abs().sum() > 0


def test_density_loss_on_a_subset_is_the_mean_over_the_drawn_rows():
    args = dict(in_dim=6, latent_dim=4, num_blocks=1, hidden_dim=8, n_modes=2, detach_input=False)
    flow = DensityFlow(**args, loss_subset=5).eval()  # eval: deterministic log-densities per row
    x = torch.randn(3, 4, 6)
    with torch.no_grad():
        per_row = flow.log_prob(x).reshape(-1)
        torch.manual_seed(7)
        got = flow.density_loss(x)
        torch.manual_seed(7)
        rows = torch.randperm(12)[:5]
        torch.testing.assert_close(got, -per_row[rows].mean())
        assert not torch.allclose(got, -per_row.mean())  # a subset, not every row
        flow.loss_subset = 12  # as many as there are: every row
        torch.testing.assert_close(flow.density_loss(x), -per_row.mean())
    flow.train()  # training: the subset's gradient reaches the flow, not the features
    y = x.clone().requires_grad_(True)
    flow.loss_subset = 5
    flow.density_loss(y).backward()
    assert y.grad is None and all(p.grad is not None for p in flow.flow.parameters() if p.requires_grad)
    with pytest.raises(ValueError, match="loss_subset"):
        DensityFlow(**args, loss_subset=0)


def test_log_prob_on_rows_is_the_full_pass_there_with_its_gradients():
    """``rows``: the selected rows' log-densities and their gradients (through the batch statistics, into
    every row's features) equal those of a pass over all rows; the others are NaN."""
    torch.manual_seed(0)
    # autoregressive: an exact log-det, the same in training and eval (the residual's training estimator
    # draws random probes, whose number depends on the rows)
    flow = DensityFlow(
        in_dim=6,
        latent_dim=4,
        num_blocks=2,
        hidden_dim=8,
        n_modes=2,
        family="autoregressive",
        detach_input=False,
    )
    x = torch.randn(3, 5, 6)
    rows = torch.rand(3, 5) < 0.4
    rows[0, 0] = True
    for train in (True, False):
        flow.train(train)
        full_x, part_x = x.clone().requires_grad_(True), x.clone().requires_grad_(True)
        full, part = flow.log_prob(full_x), flow.log_prob(part_x, rows)
        assert part.shape == (3, 5) and torch.isnan(part[~rows]).all() and torch.isfinite(part[rows]).all()
        torch.testing.assert_close(part[rows], full[rows])
        full[rows].square().sum().backward()
        part[rows].square().sum().backward()
        torch.testing.assert_close(part_x.grad, full_x.grad)
        # training: the batch statistics reach the other rows; eval: the running ones, which do not
        assert bool((part_x.grad[~rows].abs().sum(-1) > 0).all()) == train
    none = flow.log_prob(x, torch.zeros(3, 5, dtype=torch.bool))
    assert torch.isnan(none).all()
    with pytest.raises(ValueError, match="rows must be a bool mask"):
        flow.log_prob(x, rows.float())
    with pytest.raises(ValueError, match="rows must be a bool mask"):
        flow.log_prob(x, rows[:, :4])
    assert flow.fits_separately  # detach_loss_input (default) with detach_input=False
    assert not DensityFlow(in_dim=6, latent_dim=4, detach_input=True).fits_separately
    assert not DensityFlow(in_dim=6, latent_dim=4, detach_input=False, budget="centered").fits_separately


def test_evidence_budget_and_clamp():
    flow, x = _trained_flow(latent_dim=4)
    with torch.no_grad():
        le = flow.log_evidence(x[:16])
        lp = flow.log_prob(x[:16])
    torch.testing.assert_close(le, (lp + 0.5 * math.log(4 * math.pi) * 4).clamp(-30, 30))
    assert BUDGETS["dim"](16) == 16
    assert BUDGETS["constant"](16) == 0
    y = torch.tensor([-50.0, 0.0, 50.0], requires_grad=True)
    z = straight_through_clamp(y, -30, 30)
    z.sum().backward()
    assert z.tolist() == [-30.0, 0.0, 30.0]
    assert y.grad.tolist() == [1.0, 1.0, 1.0]
    with pytest.raises(ValueError, match="budget"):
        DensityFlow(budget="huge")


def test_clamp_keeps_the_clamped_value_for_huge_inputs():
    y = torch.tensor([-1.3e10, 1e12], requires_grad=True)
    z = straight_through_clamp(y, -30, 30)
    assert z.tolist() == [-30.0, 30.0]


def test_evaluating_before_training_does_not_calibrate_on_that_batch():
    # Lightning's sanity check evaluates first: nothing may be initialised from that (eval-mode) batch
    flow = DensityFlow(in_dim=6, latent_dim=4, num_blocks=2, hidden_dim=8, n_modes=2).eval()
    with torch.no_grad():
        flow.log_prob(torch.randn(64, 6) * 1e-3)
    affine = {k: v for k, v in flow.flow.state_dict().items() if k.endswith((".s", ".t"))}
    assert len(affine) == 4
    assert all(float(v.abs().max()) == 0.0 for v in affine.values())


def test_projection_has_orthonormal_rows_and_detaches_by_default():
    flow = DensityFlow(in_dim=12, latent_dim=4)
    w = flow.proj.weight
    torch.testing.assert_close(w @ w.T, torch.eye(4), atol=1e-5, rtol=0)
    x = torch.randn(16, 12, requires_grad=True)
    flow.loss(x).backward()
    assert x.grad is None


def test_evidence_is_detached_unless_asked():
    x = torch.randn(16, 6)
    assert not DensityFlow(in_dim=6, latent_dim=4).log_evidence(x).requires_grad
    assert DensityFlow(in_dim=6, latent_dim=4, evidence_gradient=True).log_evidence(x).requires_grad


# ---------------------------------------------------------------------------------------- estimators


def _trained_block(d, seed):
    """The first residual block's net of a trained d-dim flow (a sizeable Jacobian), float64."""
    flow, _ = _trained_flow(latent_dim=d, steps=60, seed=seed)
    return flow.flow.flows[0].iresblock.nnet.double()


def test_truncated_series_error_is_within_the_remainder_bound():
    """With exact traces (basis probes), the K-term series misses log det(I + J) by at most the tail
    d * sum_{k>K} rho^k / k, rho = ||J||_2 of each point (brute-force Jacobian); more terms, less error."""
    d = 4
    net = _trained_block(d, seed=1)
    x = torch.randn(64, d, dtype=torch.float64)
    _, exact = residual_log_det_exact(net, x)
    jac = torch.autograd.functional.jacobian(lambda z: net(z).sum(0), x).permute(1, 0, 2)  # (M, d, d)
    torch.testing.assert_close(exact, torch.linalg.slogdet(torch.eye(d, dtype=x.dtype) + jac).logabsdet)
    rho = torch.linalg.matrix_norm(jac, 2)
    assert 0.1 < float(rho.max()) < 1.0  # a non-trivial, contractive block
    errors = []
    for k_terms in (1, 2, 4, 8):
        _, series = residual_log_det_series(net, x, torch.eye(d, dtype=x.dtype), k_terms)
        tail = d * sum(rho**k / k for k in range(k_terms + 1, 200))
        err = (series - exact).abs()
        assert (err <= tail + 1e-12).all(), float((err - tail).max())
        errors.append(float(err.max()))
    assert errors[0] > 10 * errors[-1], errors
    assert errors[-1] < 1e-3, errors


def test_truncated_flow_matches_the_mean_of_normflows_unbiased_estimator():
    """Exact traces, 4 terms (the default eval_terms): within 0.02 nats (+ 5 standard errors) of the mean of
    400 draws of normflows' unbiased training-mode estimator, on a trained 4-d flow."""
    flow, x = _trained_flow(latent_dim=4, estimator="truncated", eval_terms=4, eval_probes=None)
    u = flow.latent(x[:32]).detach()
    with torch.no_grad():
        ours = flow.latent_log_prob(u)
    flow.flow.train()
    draws = torch.stack([flow.flow.log_prob(u).detach() for _ in range(400)])
    se = draws.std(0) / math.sqrt(len(draws))
    gap = (draws.mean(0) - ours).abs()
    assert (gap <= 0.02 + 5 * se).all(), float((gap - 5 * se).max())


def test_fixed_probes_are_an_unbiased_trace_estimate():
    """Averaged over probe seeds, the single-probe estimate equals the exact-trace one (Hutchinson with
    E[v v^T] = I), while each seed alone is deterministic and differs from it."""
    d, k_terms = 4, 3
    net = _trained_block(d, seed=2)
    x = torch.randn(16, d, dtype=torch.float64)
    _, reference = residual_log_det_series(net, x, torch.eye(d, dtype=x.dtype), k_terms)
    draws = torch.stack(
        [residual_log_det_series(net, x, probe_vectors(d, 1, s).double(), k_terms)[1] for s in range(300)]
    )
    se = draws.std(0) / math.sqrt(len(draws))
    assert ((draws.mean(0) - reference).abs() <= 5 * se + 1e-6).all()
    assert float((draws[0] - reference).abs().max()) > 1e-3
    torch.testing.assert_close(probe_vectors(d, 2, 7), probe_vectors(d, 2, 7), rtol=0, atol=0)
    assert torch.equal(probe_vectors(d, None, 0), torch.eye(d))
    assert torch.equal(probe_vectors(d, 9, 0), torch.eye(d))


def test_log_abs_det_of_large_batches_matches_eigenvalues():
    """d = 200: beyond the size where MKL's batched LU fails on CPU (the full-feature exact estimator)."""
    torch.manual_seed(0)
    a = torch.eye(200) + 0.05 * torch.randn(3, 200, 200)
    oracle = torch.linalg.eigvals(a.double()).abs().log().sum(-1).float()
    torch.testing.assert_close(_logabsdet(a), oracle, rtol=1e-4, atol=1e-3)
    small = a[:, :20, :20]
    torch.testing.assert_close(
        _logabsdet(small),
        torch.linalg.eigvals(small.double()).abs().log().sum(-1).float(),
        rtol=1e-4,
        atol=1e-4,
    )


# ------------------------------------------------------------------------------------------ families


def _map_to_base(flow, u):
    """The density-direction map latent -> base variable of a flow (normflows' inverse passes)."""
    z = u
    for layer in reversed(flow.flow.flows):
        z = layer.inverse(z)[0]
    return z


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_every_family_log_prob_is_base_density_plus_brute_force_log_det(family):
    """log f(u) = log q0(T(u)) + log |det dT/du|, the Jacobian by torch.autograd.functional.jacobian."""
    flow, x = _trained_flow(latent_dim=4, family=family)
    u = flow.latent(x[:24]).detach()
    with torch.no_grad():
        ours = flow.latent_log_prob(u)
    jac = torch.autograd.functional.jacobian(lambda v: _map_to_base(flow, v).sum(0), u).permute(1, 0, 2)
    with torch.no_grad():
        brute = flow.flow.q0.log_prob(_map_to_base(flow, u)) + torch.linalg.slogdet(jac).logabsdet
    torch.testing.assert_close(ours, brute, rtol=1e-4, atol=1e-4)
    assert float(ours.std()) > 0.1  # the flow is not trivial


def test_bad_family_or_estimator_is_a_clear_value_error():
    with pytest.raises(ValueError, match="family must be one of"):
        DensityFlow(in_dim=6, latent_dim=4, family="spline")
    with pytest.raises(ValueError, match="estimator must be one of"):
        DensityFlow(in_dim=6, latent_dim=4, estimator="stochastic")
    with pytest.raises(ValueError, match="applies to family='residual' only"):
        DensityFlow(in_dim=6, latent_dim=4, family="coupling", estimator="truncated")
    with pytest.raises(ValueError, match="eval_terms"):
        DensityFlow(in_dim=6, latent_dim=4, estimator="truncated", eval_terms=0)
    with pytest.raises(ValueError, match="not available"):
        DensityFlow(in_dim=6, latent_dim=4, family="radial").latent_log_prob(torch.zeros(2, 4), "truncated")


def test_residual_checkpoint_keys_do_not_depend_on_the_estimator():
    """Checkpoints written before estimators existed (these exact keys) load into both residual estimators."""
    lipschitz = [f"flow.flows.0.iresblock.nnet.net.{i}.beta" for i in (0, 2, 4)]
    lipschitz += [
        f"flow.flows.0.iresblock.nnet.net.{i}.{p}"
        for i in (1, 3, 5)
        for p in ("bias", "scale", "u", "v", "weight")
    ]
    expected = {
        *(
            f"flow.flows.0.iresblock.{p}"
            for p in ("geom_p", "lamb", "last_firmom", "last_n_samples", "last_secmom")
        ),
        *lipschitz,
        "flow.flows.1.s",
        "flow.flows.1.t",
        "flow.q0.loc",
        "flow.q0.log_scale",
        "flow.q0.weight_scores",
        "norm.num_batches_tracked",
        "norm.running_mean",
        "norm.running_var",
        "proj.parametrizations.weight.0.base",
        "proj.parametrizations.weight.original",
    }
    small = {"in_dim": 6, "latent_dim": 4, "num_blocks": 1, "hidden_dim": 8, "n_modes": 2}
    exact, truncated = DensityFlow(**small), DensityFlow(**small, estimator="truncated", eval_probes=2)
    assert set(exact.state_dict()) == expected == set(truncated.state_dict())
    truncated.load_state_dict(exact.state_dict(), strict=True)


# ------------------------------------------------------------------------------- config and model


def _smoke_cfg(option):
    with initialize_config_dir(CONF_DIR, version_base="1.3"):
        return compose(
            "train",
            overrides=[
                "experiment=smoke",
                "encoder=pointnext",
                "loss=bayes",
                f"flow={option}",
                "logger=none",
            ],
        )


@pytest.mark.parametrize("option", FLOW_OPTIONS)
def test_every_flow_option_instantiates_at_paper_scale(option):
    with initialize_config_dir(CONF_DIR, version_base="1.3"):
        cfg = compose("train", overrides=[f"flow={option}"])
    flow = hydra.utils.instantiate(cfg.flow, _convert_="all")
    assert isinstance(flow, DensityFlow)
    assert flow.in_dim == 240
    assert flow.family == cfg.flow.family
    assert flow.latent_dim == (cfg.flow.latent_dim or 240)


@pytest.mark.parametrize("option", FLOW_OPTIONS)
def test_every_flow_option_gives_the_same_evidence_twice_in_the_whole_model(option):
    """model.eval(): two forwards of one batch give identical evidence, and a contact's evidence does not
    depend on the other contacts it is evaluated with."""
    from vmfcontact.checkpoint import build_model

    torch.manual_seed(0)
    np.random.seed(0)
    model, _ = build_model(_smoke_cfg(option))
    xyz = torch.rand(2, 2048, 3) * torch.tensor([0.3, 0.3, 0.1])
    normals = torch.nn.functional.normalize(torch.randn(2, 2048, 3), dim=-1)
    with torch.no_grad():
        feats = model.encoder(xyz).features
    opt = torch.optim.Adam(model.flow.parameters(), lr=1e-2)
    for _ in range(10):  # make the flow non-trivial (its residual blocks start as the identity)
        opt.zero_grad()
        model.flow.loss(feats).backward()
        opt.step()
        model.flow.update_lipschitz(5)
    model.eval()
    with torch.no_grad():
        a, b = model(xyz, normals, use_folding=False), model(xyz, normals, use_folding=False)
        alone = model.flow.log_prob(a.features[:1, :100])
    assert a.log_evidence.shape == (2, 256)
    assert torch.isfinite(a.log_evidence).all()
    assert torch.equal(a.log_evidence, b.log_evidence)
    assert torch.equal(a.posterior_kappa, b.posterior_kappa)
    assert float(a.log_evidence.std()) > 1e-3
    torch.testing.assert_close(alone, a.log_density[:1, :100], rtol=1e-5, atol=1e-5)
    if model.flow.family == "residual":  # normflows' own eval estimator would not pass the test above
        u = model.flow.latent(a.features[0])
        assert not torch.equal(model.flow.flow.log_prob(u), model.flow.flow.log_prob(u))


def test_centered_budget_gives_a_typical_training_contact_the_target_evidence():
    """budget=centered: after training-mode passes, a training contact's mean log m is the target (the running
    mean of log f converges on fixed data), OOD inputs get less, and only that budget stores the buffer."""
    torch.manual_seed(0)
    flow = DensityFlow(
        in_dim=6, latent_dim=4, budget="centered", target_log_evidence=2.0, family="autoregressive"
    )
    x = torch.randn(400, 6)
    with torch.no_grad():
        for _ in range(600):  # the running mean forgets its start as 0.99^600 ~ 2e-3
            flow.log_evidence(x)
    flow.eval()
    with torch.no_grad():
        le = flow.log_evidence(x)
        far = flow.log_evidence(x + 6.0)
    center = float(flow.log_prob_center)
    assert abs(center - float(flow.log_prob(x).mean())) < 0.05, center
    assert abs(float(le.mean()) - 2.0) < 0.05, float(le.mean())
    assert float(far.mean()) < float(le.mean()) - 5.0
    assert "log_prob_center" in flow.state_dict()
    assert "log_prob_center" not in DensityFlow(in_dim=6, latent_dim=4, family="autoregressive").state_dict()


def test_centered_budget_before_any_training_step_is_the_target_plus_log_f():
    flow = DensityFlow(
        in_dim=6, latent_dim=4, budget="centered", target_log_evidence=1.5, family="coupling"
    ).eval()
    x = torch.randn(8, 6)
    with torch.no_grad():
        torch.testing.assert_close(flow.log_evidence(x), (1.5 + flow.log_prob(x)).clamp(-30, 30))
    assert torch.isnan(flow.log_prob_center)


def test_evidence_clamp_must_stay_where_the_posterior_update_is_finite():
    """The clamp's upper end is bounded by what the exact posterior update can square in float32."""
    for bad in ((-30.0, 60.0), (10.0, -10.0)):
        with pytest.raises(ValueError, match="log_evidence_range"):
            DensityFlow(in_dim=6, latent_dim=4, family="coupling", log_evidence_range=bad)
    m = torch.tensor(math.exp(MAX_LOG_EVIDENCE))
    prior, mean = torch.tensor([0.0, 0.0, 1.0]), torch.tensor([1.0, 0.0, 0.0])
    assert torch.isfinite(posterior_update(prior, 1.0, mean, m)[1])
    assert not torch.isfinite(posterior_update(prior, 1.0, mean, m * math.e)[1])  # one nat more overflows
