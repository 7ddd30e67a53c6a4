"""The contact heads: the concentration head's optional view of the prior, in the heads and the model."""

import pytest
import torch
from hydra import compose, initialize_config_dir

from vmfcontact import CONF_DIR
from vmfcontact.checkpoint import build_model
from vmfcontact.nn.heads import ContactHeads

torch.set_num_threads(1)


def _heads(**kw) -> ContactHeads:
    torch.manual_seed(0)
    return ContactHeads(in_dim=16, hidden_dim=32, num_bins=4, **kw)


def test_the_concentration_sees_the_mean_agreement_with_the_prior_and_nothing_else_changes():
    feats = torch.randn(2, 50, 16)
    heads = _heads(concentration_sees_prior=True)
    with torch.no_grad():
        mean = heads(feats, torch.nn.functional.normalize(torch.randn(2, 50, 3), dim=-1)).mean
        along, against = heads(feats, mean), heads(feats, -mean)  # cos +1 and -1
    assert not torch.allclose(along.kappa, against.kappa)
    torch.testing.assert_close(along.mean, against.mean)
    torch.testing.assert_close(along.score_logit, against.score_logit)
    # the same weights without the extra input column (zeroed) give the agreement-blind concentration
    with torch.no_grad():
        heads.concentration[0].weight[:, -1] = 0.0
        blind = heads(feats, mean).kappa
        assert torch.allclose(blind, heads(feats, -mean).kappa)
    with pytest.raises(ValueError, match="prior_direction must be"):
        heads(feats)


@pytest.mark.parametrize("detach", [False, True])
def test_the_agreement_gives_the_mean_head_no_gradient(detach):
    heads = _heads(concentration_sees_prior=True, detach_concentration=detach)
    feats = torch.randn(2, 50, 16)
    prior = torch.nn.functional.normalize(torch.randn(2, 50, 3), dim=-1)
    heads(feats, prior).kappa.log().sum().backward()
    assert all(p.grad is None or not p.grad.any() for p in heads.direction.parameters())
    assert heads.concentration[0].weight.grad[:, -1].abs().sum() > 0  # the agreement column learns


def test_a_model_whose_concentration_sees_the_prior_responds_to_the_normals():
    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        cfg = compose("train", ["experiment=smoke", "model.heads.concentration_sees_prior=true"])
    torch.manual_seed(0)
    model, _ = build_model(cfg)
    model.eval()
    xyz = torch.rand(1, 2048, 3) * torch.tensor([0.3, 0.3, 0.1])
    normals = torch.nn.functional.normalize(torch.randn(1, 2048, 3), dim=-1)
    with torch.no_grad():
        a, b = model(xyz, normals, use_folding=False), model(xyz, -normals, use_folding=False)
    torch.testing.assert_close(a.baseline, b.baseline)  # the mean does not use the normals
    assert torch.isfinite(a.kappa).all() and not torch.allclose(a.kappa, b.kappa)
