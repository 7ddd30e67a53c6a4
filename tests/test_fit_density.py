"""vmfcontact.fit_density: a stage density fitted to a trained checkpoint (the smoke model, real scenes)."""

import hashlib

import pytest
import torch
from conftest import assert_one_line_error, cli
from test_clear import _stored
from test_evaluate import _train

from vmfcontact.checkpoint import load_checkpoint
from vmfcontact.fit_density import evidence_offset, fit_density, fit_stage_density, stage_rows
from vmfcontact.nn.stage_density import StageDensity


def _digest(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def fitted(smoke_ckpt, tmp_path_factory):
    before = _digest(smoke_ckpt)
    out = tmp_path_factory.mktemp("fit") / "stage1.ckpt"
    fit_density(smoke_ckpt, out, steps=60, train_files=4, rows=256, lr=3e-3, stage=1)
    assert _digest(smoke_ckpt) == before  # the input checkpoint is left as it is
    return out


def test_the_fitted_checkpoint_combines_the_two_evidences_by_the_less_familiar(fitted, smoke_ckpt):
    """The written checkpoint loads with its stage density; in eval mode a contact's log m is the minimum of
    the flow's and the stage log-density mapped by the stored statistics (clamped), computed here by hand."""
    base, _, _, _ = load_checkpoint(smoke_ckpt)
    model, _, cfg, _ = load_checkpoint(fitted)
    assert base.stage_flow is None and model.stage_flow is not None
    assert (
        cfg["model"]["stage_flow"]["stage"] == 1 and cfg["model"]["stage_flow"]["normalization"] == "whiten"
    )
    stats = model.stage_flow.stats
    assert torch.isfinite(stats).all() and stats[1] > 0 and stats[3] > 0
    torch.manual_seed(0)
    pts = torch.rand(2, 1024, 3) * 0.2
    nrm = torch.nn.functional.normalize(torch.randn(2, 1024, 3), dim=-1)
    with torch.no_grad():
        flow_only = base(pts, nrm, use_folding=False)
        out = model(pts, nrm, use_folding=False)
    mapped = stats[0] + (out.stage_log_density - stats[2]) * (stats[1] / stats[3]).sqrt()
    lo, hi = model.flow.log_evidence_range
    offset = cfg["model"]["stage_flow"]["evidence_offset"]  # the certainty budget (quantile 0.05 by default)
    assert offset == model.stage_flow.evidence_offset and offset != 0.0
    want = (torch.minimum(flow_only.log_evidence, mapped.clamp(lo, hi)) + offset).clamp(lo, hi)
    torch.testing.assert_close(out.log_evidence, want)


def test_evidence_offset_leaves_the_quantile_below_the_concentration():
    """Against NumPy's quantile: after the shift, that fraction of rows has log m < log kappa."""
    import numpy as np

    g = torch.Generator().manual_seed(0)
    log_m, log_kappa = 15.0 + 3.0 * torch.randn(4001, generator=g), 2.0 + torch.randn(4001, generator=g)
    for q in (0.02, 0.05, 0.3):
        off = evidence_offset(log_m, log_kappa, q)
        assert off == pytest.approx(-np.quantile((log_m - log_kappa).double().numpy(), q))
        below = float(((log_m + off) < log_kappa).double().mean())
        assert abs(below - q) <= 1.0 / 4001
    for bad in (0.0, 1.0, -0.1):
        with pytest.raises(ValueError, match="quantile"):
            evidence_offset(log_m, log_kappa, bad)
    with pytest.raises(ValueError, match=r"\(R, C\)"):
        evidence_offset(log_m, log_kappa[:-1], 0.05)


def test_the_fit_raises_the_likelihood_of_training_contacts(smoke_ckpt, smoke_data):
    """Adam steps on the stage flow's NLL lower it on the contacts it was fitted to (first vs last loss), and
    the statistics are those of the held-out rows given (mean and variance of log m and of log p)."""
    from vmfcontact.data.datamodule import scene_files

    model, _, cfg, _ = load_checkpoint(smoke_ckpt)
    density = StageDensity(
        in_dim=model.encoder.level_dims[1], stage=1, latent_dim=None, normalization="whiten"
    )
    files = scene_files(smoke_data["id"])
    torch.manual_seed(0)
    feats, log_m, _ = stage_rows(model, density, files[:4], dict(cfg["data"]))
    held = stage_rows(model, density, files[4:6], dict(cfg["data"]))[:2]
    assert feats.shape[1] == model.encoder.level_dims[1] and log_m.shape == feats.shape[:1]
    history = fit_stage_density(density, feats, log_m, steps=150, rows=512, lr=3e-3, held_out=held)
    assert history[-1] < history[0] - 5.0, history
    with torch.no_grad():
        log_p = density.flow.log_prob(held[0])
    want = torch.stack([held[1].mean(), held[1].var(correction=0), log_p.mean(), log_p.var(correction=0)])
    torch.testing.assert_close(density.stats, want)
    with pytest.raises(ValueError, match="finite"):
        fit_stage_density(density, feats.clone().fill_(float("nan")), log_m, steps=1)
    with pytest.raises(ValueError, match=r"\(R, C\)"):
        fit_stage_density(density, feats, log_m[:-1], steps=1)


def test_bad_requests_are_refused_and_write_nothing(smoke_ckpt, smoke_data, tmp_path):
    with pytest.raises(ValueError, match="input checkpoint"):
        fit_density(smoke_ckpt, smoke_ckpt, steps=1)
    with pytest.raises(ValueError, match="stages"):
        fit_density(smoke_ckpt, tmp_path / "a.ckpt", steps=1, stage=9)
    with pytest.raises(ValueError, match="unknown stage density argument"):
        fit_density(smoke_ckpt, tmp_path / "a.ckpt", steps=1, colour="red")
    cosine = _train("cosine", "false", smoke_data, tmp_path / "cosine") / "checkpoints" / "last.ckpt"
    with pytest.raises(ValueError, match="no flow"):
        fit_density(cosine, tmp_path / "a.ckpt", steps=1)
    assert not (tmp_path / "a.ckpt").exists()
    r = cli("vmfcontact.fit_density", f"ckpt={tmp_path / 'missing.ckpt'}")
    assert_one_line_error(r, "does not exist")
    r = cli("vmfcontact.fit_density", f"ckpt={smoke_ckpt}", "normalization=layer")
    assert_one_line_error(r, "normalization")
    r = cli("vmfcontact.fit_density", f"ckpt={smoke_ckpt}", "combine=max")
    assert_one_line_error(r, "combine must be one of")
    with pytest.raises(ValueError, match="quantile"):
        fit_density(smoke_ckpt, tmp_path / "b.ckpt", steps=1, quantile=1.5)
    assert not (tmp_path / "b.ckpt").exists()
    fit_density(smoke_ckpt, tmp_path / "c.ckpt", steps=1, train_files=2, stage=1, quantile=None)
    _, _, cfg, _ = load_checkpoint(tmp_path / "c.ckpt")
    assert cfg["model"]["stage_flow"]["evidence_offset"] == 0.0  # quantile=None: the flow's scale


def test_the_stage_density_lowers_the_certainty_and_leaves_the_executed_direction_as_trained(
    fitted, smoke_ckpt, smoke_data, tmp_path
):
    """``direction_evidence="flow"`` (the default): a fitted checkpoint's grasps are its parent's, pose for
    pose, with the certainty of the combined evidence; ``"combined"``: the baselines are the conjugate update
    ``normalize(k0 mu0 + m mu_c)`` of the combined evidence, by hand. The clear CLI's stale check compares the
    option only for a checkpoint with a stage density."""
    import numpy as np

    from vmfcontact.clear import stale_reason
    from vmfcontact.data.scene import load_scene
    from vmfcontact.predict import GraspPredictor

    torch.set_num_threads(1)
    scene = load_scene(sorted(smoke_data["id"].glob("scene_*.npz"))[0])
    kw = dict(points=scene.points, normals=scene.normals, seed=3, table_height=0.0)
    parent = GraspPredictor.from_checkpoint(smoke_ckpt).predict(**kw)
    flow = GraspPredictor.from_checkpoint(fitted)
    assert flow.direction_evidence == "flow"
    g = flow.predict(**kw)
    np.testing.assert_allclose(g.poses, parent.poses, atol=1e-6)
    np.testing.assert_allclose(g.kappa, parent.kappa, rtol=1e-6)
    assert not np.allclose(g.posterior_kappa, parent.posterior_kappa)  # the stage density's evidence

    combined = GraspPredictor.from_checkpoint(fitted, direction_evidence="combined")
    seen = {}
    forward = combined.model.forward
    combined.model.forward = lambda *a, **k: seen.setdefault("out", forward(*a, **k))
    c = combined.predict(**kw)
    out = seen["out"]
    eta = out.prior_kappa * out.prior_direction[0] + out.log_evidence[0].exp()[:, None] * out.baseline[0]
    np.testing.assert_allclose(c.baselines, torch.nn.functional.normalize(eta, dim=-1).numpy(), atol=1e-5)
    np.testing.assert_allclose(c.posterior_kappa, g.posterior_kappa, rtol=1e-6)
    np.testing.assert_allclose(c.contacts, g.contacts, atol=1e-7)
    with pytest.raises(ValueError, match="direction_evidence must be one of"):
        GraspPredictor.from_checkpoint(fitted, direction_evidence="posterior")

    # the model: its direction is the flow evidence's posterior, its parent's; set to combined, the full one
    model, parent_model = flow.model, GraspPredictor.from_checkpoint(smoke_ckpt).model
    pts = torch.rand(1, 1024, 3) * 0.2
    nrm = torch.nn.functional.normalize(torch.randn(1, 1024, 3), dim=-1)
    with torch.no_grad():
        mine, theirs = model(pts, nrm, use_folding=False), parent_model(pts, nrm, use_folding=False)
        torch.testing.assert_close(mine.direction, theirs.direction)
        torch.testing.assert_close(mine.flow_log_evidence, theirs.log_evidence)
        model.set_direction_evidence("combined")
        assert model(pts, nrm, use_folding=False).direction.equal(mine.posterior_direction)
    model.set_direction_evidence("flow")
    with pytest.raises(ValueError, match="direction_evidence must be one of"):
        model.set_direction_evidence("stage")
    # the evaluation reports the executed direction's error, and the certainty of the combined evidence
    from vmfcontact.evaluate import evaluate

    ev = {c: evaluate(ckpt=c, out=tmp_path / f"eval_{i}.json") for i, c in enumerate((smoke_ckpt, fitted))}
    before, after = (ev[c]["test"] for c in (smoke_ckpt, fitted))
    assert after["angle_deg"] == pytest.approx(before["angle_deg"], rel=1e-6)
    assert after["log_evidence"] != pytest.approx(before["log_evidence"])
    assert ev[fitted]["config"]["direction_evidence"] == "flow"

    stored = {**_stored(None, width_offset=0.01), "policy": "model[score]"}
    for ckpt, why in ((smoke_ckpt, None), (fitted, "direction_evidence='combined'")):
        run = {**stored, "ckpt": str(ckpt)}  # a run from before the option: the stage density moved it
        got = stale_reason(run, [f"ckpt={ckpt}", "objects=everyday"])
        assert got is None if why is None else why in got, got
        assert stale_reason(run, [f"ckpt={ckpt}", "objects=everyday", "direction_evidence=combined"]) is None
