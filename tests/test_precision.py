"""Mixed precision (trainer.precision): 16-mixed and bf16-mixed smoke runs, the gradient guard next to
GradScaler, float32 regions under autocast, the early error for a GPU torch cannot see."""

import json
from types import SimpleNamespace

import pytest
import torch
from test_train import compose_cfg, data_overrides

from vmfcontact.checkpoint import build_model
from vmfcontact.train import TrainConfigError, check_trainer_config, run

FAST = ["max_steps=4", "pretrain_steps=2", "trainer.check_val_every_n_epoch=100", "logger=none"]


@pytest.mark.parametrize("precision", ["16-mixed", "bf16-mixed"])
def test_mixed_precision_smoke_run(precision, smoke_data, tmp_path):
    cfg = compose_cfg(
        [
            "experiment=smoke",
            "encoder=pointnext",
            "loss=bayes",
            "recon=true",
            f"trainer.precision={precision}",
            *FAST,
            *data_overrides(smoke_data),
        ],
        tmp_path,
    )
    run(cfg)
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["global_step"] == 4
    for split in ("val", "test"):
        assert saved[split]["log_evidence"] is not None
        assert saved[split]["angle_deg"] is not None
    ckpt = torch.load(tmp_path / "checkpoints" / "last.ckpt", weights_only=False)
    if precision == "16-mixed":
        # float16 autocast with a GradScaler, also on CPU; its first steps overflow at the initial scale
        # 2**16,
        # the scaler skips them and backs off: the gradient guard must let those steps through
        assert ckpt["MixedPrecision"]["scale"] < 2.0**16
    else:
        assert "MixedPrecision" not in ckpt or ckpt["MixedPrecision"] == {}  # bf16: no scaler


def _module(tmp_path):
    from vmfcontact.lit import VmfContactModule

    cfg = compose_cfg(["experiment=smoke", "encoder=pointnet2", "loss=nll", "logger=none"], tmp_path)
    return VmfContactModule(*build_model(cfg))


def _fake_trainer(scaler):
    return SimpleNamespace(
        strategy=SimpleNamespace(precision_plugin=SimpleNamespace(scaler=scaler)), global_step=0
    )


def test_gradient_guard_lets_grad_scaler_skip_overflow_steps(tmp_path):
    module = _module(tmp_path)
    params = list(module.parameters())
    for p in params:
        p.grad = torch.ones_like(p)
    params[0].grad.view(-1)[0] = float("inf")
    module._trainer = _fake_trainer(torch.amp.GradScaler("cpu"))
    for _ in range(module.MAX_SCALER_SKIPS):
        module.on_before_optimizer_step(None)  # an expected overflow step: the scaler skips it
    with pytest.raises(FloatingPointError, match="consecutive steps"):
        module.on_before_optimizer_step(None)  # overflowing at every scale: diverged
    params[0].grad.fill_(1.0)
    module.on_before_optimizer_step(None)
    assert module._scaler_skips == 0  # a finite step resets the count
    module._trainer = _fake_trainer(None)  # 32-true / bf16-mixed: no scaler, the guard fires at once
    params[0].grad.view(-1)[0] = float("nan")
    with pytest.raises(FloatingPointError, match="non-finite gradients at step 0"):
        module.on_before_optimizer_step(None)


def test_real_grad_scaler_on_cpu_skips_an_overflowing_step():
    """torch's GradScaler on CPU: the unscaled gradients of an overflowing float16 step are inf (what the
    guard sees) and scaler.step leaves the weights untouched."""
    w = torch.nn.Parameter(torch.ones(4))
    opt = torch.optim.SGD([w], lr=0.1)
    scaler = torch.amp.GradScaler("cpu", init_scale=2.0**16)
    with torch.autocast("cpu", dtype=torch.float16):
        loss = (torch.nn.functional.linear(torch.full((1, 4), 60000.0), w[None])).sum()
    scaler.scale(loss).backward()
    scaler.unscale_(opt)
    assert not torch.isfinite(w.grad).all()
    scaler.step(opt)
    scaler.update()
    assert torch.equal(w.detach(), torch.ones(4))
    assert scaler.get_scale() == 2.0**15


def test_heads_flow_posterior_and_losses_are_float32_under_bf16_autocast(tmp_path):
    from vmfcontact.lit import VmfContactModule

    cfg = compose_cfg(
        ["experiment=smoke", "encoder=spotr", "loss=bayes", "recon=true", "logger=none"], tmp_path
    )
    module = VmfContactModule(*build_model(cfg)).eval()
    g = torch.Generator().manual_seed(0)
    xyz = torch.rand(1, 512, 3, generator=g) * 0.3
    normals = torch.nn.functional.normalize(torch.randn(1, 512, 3, generator=g), dim=-1)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = module.model(xyz, normals)
        cast = out.float32()
    for name in (
        "baseline",
        "kappa",
        "log_density",
        "log_evidence",
        "posterior_direction",
        "posterior_kappa",
        "contacts",
    ):
        assert getattr(out, name).dtype == torch.float32, name
    assert (
        cast.patches.dtype == torch.float32
    )  # the folding head may run in bf16; the Chamfer loss sees float32
    assert cast.log_evidence is out.log_evidence  # float32 tensors are not copied


def test_a_gpu_trainer_without_a_visible_gpu_is_one_clear_error(tmp_path, monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    cfg = compose_cfg(["experiment=smoke", "trainer=gpu", "logger=none"], tmp_path)
    with pytest.raises(TrainConfigError, match=r"trainer.accelerator=gpu but torch .* sees no CUDA GPU"):
        check_trainer_config(cfg)
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    with pytest.raises(TrainConfigError, match=r"trainer.devices=2 but torch sees 1"):
        check_trainer_config(
            compose_cfg(["experiment=smoke", "trainer=gpu", "trainer.devices=2", "logger=none"], tmp_path)
        )
    with pytest.raises(TrainConfigError, match="trainer.precision='8-mixed'"):
        check_trainer_config(
            compose_cfg(["experiment=smoke", "trainer.precision=8-mixed", "logger=none"], tmp_path)
        )
    check_trainer_config(
        compose_cfg(["experiment=smoke", "trainer.precision=bf16-mixed", "logger=none"], tmp_path)
    )
