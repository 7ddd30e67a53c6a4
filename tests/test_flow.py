"""The density flow: exact eval log-density against normflows' own exact 2-D path and a quadrature of
the density; the stochastic training estimator agrees in expectation; evidence clamp and budgets."""

import math

import normflows as nf
import pytest
import torch

from vmfcontact.nn.flow import BUDGETS, DensityFlow, straight_through_clamp


def _trained_flow(latent_dim, in_dim=6, steps=30, seed=0):
    torch.manual_seed(seed)
    flow = DensityFlow(in_dim=in_dim, latent_dim=latent_dim, num_blocks=2, hidden_dim=16, n_modes=3)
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
        ours = flow._exact_log_prob(u)
        theirs = flow.flow.log_prob(u)  # normflows computes 2-D Jacobians exactly in eval mode
    torch.testing.assert_close(ours, theirs, rtol=1e-4, atol=1e-4)


def test_density_integrates_to_one():
    flow, _ = _trained_flow(latent_dim=2)
    g = torch.linspace(-9, 9, 301)
    grid = torch.stack(torch.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    with torch.no_grad():
        dens = flow._exact_log_prob(grid).exp()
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
    gap = (draws.mean(0) - flow._exact_log_prob(u).detach()).abs()
    assert (gap <= 5 * se + 1e-3).all(), (gap / se).max()


def test_log_prob_gradients_flow_in_training():
    flow = DensityFlow(in_dim=6, latent_dim=4, num_blocks=1, hidden_dim=8, n_modes=2, detach_input=False, evidence_gradient=True)
    x = torch.randn(32, 6, requires_grad=True)
    flow.loss(x).backward()
    assert torch.isfinite(x.grad).all() and x.grad.abs().sum() > 0
    assert all(p.grad is not None for p in flow.parameters() if p.requires_grad)


def test_evidence_budget_and_clamp():
    flow, x = _trained_flow(latent_dim=4)
    with torch.no_grad():
        le = flow.log_evidence(x[:16])
        lp = flow.log_prob(x[:16])
    torch.testing.assert_close(le, (lp + 0.5 * math.log(4 * math.pi) * 4).clamp(-30, 30))
    assert BUDGETS["dim"](16) == 16 and BUDGETS["constant"](16) == 0
    y = torch.tensor([-50.0, 0.0, 50.0], requires_grad=True)
    z = straight_through_clamp(y, -30, 30)
    z.sum().backward()
    assert z.tolist() == [-30.0, 0.0, 30.0] and y.grad.tolist() == [1.0, 1.0, 1.0]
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
    assert len(affine) == 4 and all(float(v.abs().max()) == 0.0 for v in affine.values())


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
