"""The stage density (vmfcontact.nn.stage_density): its combination with the flow's evidence against hand
computations, its running statistics, the model's checks, and that it flags features unlike its training
data where the flow's evidence does not."""

from __future__ import annotations

import pytest
import torch
from test_train import compose_cfg

from vmfcontact.checkpoint import build_model
from vmfcontact.metrics.ood import ood_detection
from vmfcontact.nn.flow import CENTER_MOMENTUM
from vmfcontact.nn.stage_density import StageDensity


def _tiny(in_dim: int = 6) -> StageDensity:
    return StageDensity(stage=0, in_dim=in_dim, latent_dim=None, num_blocks=2, hidden_dim=16, n_modes=3)


def test_eval_mode_takes_the_smaller_of_the_flow_and_the_mapped_stage_evidence():
    sd = _tiny().eval()
    sd.stats.copy_(torch.tensor([10.0, 4.0, -2.0, 1.0]))  # mean, var of log m; mean, var of log f_stage
    log_m = torch.full((3,), 12.0)
    log_p = torch.tensor([-2.0, -3.0, 0.0])
    # mapped = 10 + (log_p + 2) * sqrt(4 / 1) = [10, 8, 14]
    torch.testing.assert_close(sd.combine(log_m, log_p, -30.0, 40.0), torch.tensor([10.0, 8.0, 12.0]))
    # the mapped evidence is clamped like the flow's: [9, 8, 9], then the minimum with 12
    torch.testing.assert_close(sd.combine(log_m, log_p, -30.0, 9.0), torch.tensor([9.0, 8.0, 9.0]))


def test_combine_mean_averages_the_two_z_scores_on_the_flows_scale():
    sd = StageDensity(
        stage=0, in_dim=6, latent_dim=None, num_blocks=2, hidden_dim=16, n_modes=3, combine="mean"
    )
    sd.eval()
    sd.stats.copy_(torch.tensor([10.0, 4.0, -2.0, 1.0]))
    log_m = torch.tensor([12.0, 10.0, 6.0])  # z = 1, 0, -2 on the flow's scale (sd 2)
    log_p = torch.tensor([-1.0, -4.0, -2.0])  # z = 1, -2, 0
    # 10 + 2 * (z_flow + z_stage) / sqrt(2)
    want = 10.0 + 2.0 * torch.tensor([2.0, -2.0, -2.0]) / 2**0.5
    torch.testing.assert_close(sd.combine(log_m, log_p, -30.0, 40.0), want)
    torch.testing.assert_close(sd.combine(log_m, log_p, -30.0, 11.0), want.clamp(max=11.0))
    with pytest.raises(ValueError, match="combine must be one of"):
        StageDensity(stage=0, in_dim=6, combine="max")


def test_the_evidence_offset_shifts_the_combined_evidence_in_eval_mode_only():
    sd = StageDensity(stage=0, in_dim=6, latent_dim=None, num_blocks=2, hidden_dim=16, n_modes=3,
                      evidence_offset=-5.0)  # fmt: skip
    sd.eval()
    sd.stats.copy_(torch.tensor([10.0, 4.0, -2.0, 1.0]))
    log_m, log_p = torch.full((3,), 12.0), torch.tensor([-2.0, -3.0, 0.0])  # min: [10, 8, 12]
    torch.testing.assert_close(sd.combine(log_m, log_p, -30.0, 40.0), torch.tensor([5.0, 3.0, 7.0]))
    torch.testing.assert_close(sd.combine(log_m, log_p, 4.0, 40.0), torch.tensor([5.0, 4.0, 7.0]))
    sd.train()
    torch.testing.assert_close(sd.combine(log_m, log_p, -30.0, 40.0), log_m)


def test_before_any_training_batch_the_evidence_is_the_flows():
    sd = _tiny().eval()
    log_m = torch.tensor([1.0, 2.0])
    torch.testing.assert_close(sd.combine(log_m, torch.tensor([-50.0, 50.0]), -30.0, 40.0), log_m)


def test_training_mode_updates_the_statistics_and_returns_the_flows_evidence():
    sd = _tiny().train()
    log_m = torch.tensor([1.0, 3.0, float("nan"), 5.0])
    log_p = torch.tensor([0.0, 2.0, 7.0, 4.0])
    out = sd.combine(log_m, log_p, -30.0, 40.0)
    torch.testing.assert_close(out, log_m, equal_nan=True)  # unchanged: the loss trains on the flow's
    ok = torch.tensor([True, True, False, True])  # the pair with a NaN is left out
    first = torch.tensor(
        [log_m[ok].mean(), log_m[ok].var(unbiased=False), 2.0, log_p[ok].var(unbiased=False)]
    )
    torch.testing.assert_close(sd.stats, first)
    sd.combine(torch.full((4,), 9.0), torch.full((4,), -1.0), -30.0, 40.0)
    second = first + CENTER_MOMENTUM * (torch.tensor([9.0, 0.0, -1.0, 0.0]) - first)
    torch.testing.assert_close(sd.stats, second)


def test_the_statistics_are_stored_with_the_weights():
    sd = _tiny()
    assert "stats" in sd.state_dict()
    again = _tiny()
    sd.stats.copy_(torch.tensor([1.0, 2.0, 3.0, 4.0]))
    again.load_state_dict(sd.state_dict())
    torch.testing.assert_close(again.stats, sd.stats)


def test_stage_density_flags_features_unlike_its_training_data():
    """A flow whose evidence says nothing (log m ~ N(20, 1) on every contact) combined with a stage density
    trained on one cluster of stage features: contacts whose stage features come from another cluster get
    less evidence (per-contact AUROC > 0.95, mean gap > 2 nats)."""
    torch.manual_seed(0)
    sd = _tiny(in_dim=6)
    opt = torch.optim.Adam(sd.parameters(), lr=1e-2)
    familiar = lambda n: torch.randn(1, n, 6) * 0.5  # noqa: E731
    for _ in range(300):
        feats = familiar(256)
        xyz = torch.rand(1, 256, 3)
        log_p = sd.log_prob([(xyz, feats)], xyz)  # contacts at the stage points: their own features
        sd.combine(20.0 + torch.randn_like(log_p), log_p, -30.0, 40.0)
        loss = -log_p.mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    sd.eval()
    xyz = torch.rand(1, 400, 3)
    with torch.no_grad():
        flow_evidence = 20.0 + torch.randn(2, 1, 400)  # the same distribution for both sets
        seen = sd.combine(flow_evidence[0], sd.log_prob([(xyz, familiar(400))], xyz), -30.0, 40.0)
        unseen_feats = torch.randn(1, 400, 6) * 0.5 + torch.tensor([1.5, -1.5, 1.5, 0.0, 0.0, 0.0])
        unseen = sd.combine(flow_evidence[1], sd.log_prob([(xyz, unseen_feats)], xyz), -30.0, 40.0)
    assert float(seen.mean() - unseen.mean()) > 2.0, (float(seen.mean()), float(unseen.mean()))
    assert ood_detection(-seen.flatten(), -unseen.flatten())["auroc"] > 0.95
    assert bool((seen <= flow_evidence[0]).all())  # never above the flow's own evidence


def test_the_stage_features_are_taken_at_each_contacts_nearest_stage_point():
    sd = _tiny(in_dim=2)
    xyz = torch.tensor([[[0.0, 0, 0], [1.0, 0, 0], [0, 1.0, 0]]])
    feats = torch.tensor([[[1.0, 1.0], [2.0, 2.0], [3.0, 3.0]]])
    contacts = torch.tensor([[[0.9, 0.1, 0], [0.1, 0.8, 0], [0.0, 0.0, 0.1]]])
    torch.testing.assert_close(
        sd.features([(xyz, feats)], contacts), torch.tensor([[[2.0, 2], [3, 3], [1, 1]]])
    )


def test_the_model_builds_the_stage_flow_for_the_encoders_stage_and_checks_it(tmp_path):
    cfg = compose_cfg(_cfg_args(), tmp_path)
    model, _ = build_model(cfg)
    assert model.stage_flow.flow.in_dim == model.encoder.level_dims[2]
    assert set(p for p in model.stage_flow.parameters()) <= set(model.parameter_groups()["flow"])
    torch.manual_seed(0)
    xyz = torch.rand(2, 2048, 3) * 0.2
    normals = torch.nn.functional.normalize(torch.randn(2, 2048, 3), dim=-1)
    model.train()
    out = model(xyz, normals)
    assert out.stage_log_density.shape == out.log_evidence.shape
    out.stage_log_density.mean().backward()  # the stage flow's loss reaches its flow, never the encoder
    assert all(p.grad is None for p in model.encoder.parameters())
    assert any(p.grad is not None for p in model.stage_flow.parameters())
    assert torch.isfinite(model.stage_flow.stats).all()  # updated by the training forward
    with pytest.raises(ValueError, match="does not exist"):
        build_model(compose_cfg([*_cfg_args(), "model.stage_flow.stage=9"], tmp_path))
    with pytest.raises(ValueError, match="channels"):
        build_model(compose_cfg([*_cfg_args(), "model.stage_flow.in_dim=100"], tmp_path))


def test_a_stage_flow_needs_a_flow(tmp_path):
    cfg = compose_cfg(["experiment=smoke", "encoder=pointnext", "loss=nll", "stage_flow=stage2"], tmp_path)
    model, _ = build_model(cfg)  # no flow (NLL): the stage density is not built either
    assert model.flow is None
    assert model.stage_flow is None
    from vmfcontact.nn.model import VmfContact

    with pytest.raises(ValueError, match="needs a flow"):
        VmfContact(model.encoder, model.heads, flow=None, stage_flow=_tiny())


def _cfg_args() -> list[str]:
    return ["experiment=smoke", "encoder=pointnext", "loss=bayes", "stage_flow=stage2"]


def test_train_and_evaluate_with_a_stage_density_and_without_it(smoke_data, tmp_path):
    """A smoke run with stage_flow=stage2 trains, saves and loads the stage density; evaluate's
    stage_density=false ablation gives the flow's evidence alone, never below the combined one."""
    from test_train import FAST, data_overrides

    from vmfcontact.evaluate import evaluate
    from vmfcontact.train import run

    run_dir = tmp_path / "run"
    cfg = compose_cfg([*_cfg_args(), *FAST, "run_test=false", *data_overrides(smoke_data)], run_dir)
    run(cfg)
    ckpt = run_dir / "checkpoints" / "last.ckpt"
    state = torch.load(ckpt, weights_only=True)["state_dict"]
    assert torch.isfinite(state["model.stage_flow.stats"]).all()  # trained statistics are stored
    both = evaluate(ckpt=ckpt, out=tmp_path / "both" / "eval.json")
    alone = evaluate(ckpt=ckpt, out=tmp_path / "alone" / "eval.json", stage_density=False)
    assert both["config"]["stage_density"] is True
    assert alone["config"]["stage_density"] is False
    for split in ("test", "ood"):
        assert both[split]["log_evidence"] <= alone[split]["log_evidence"] + 1e-5  # the minimum of the two
    assert both["test"]["angle_deg"] is not None
