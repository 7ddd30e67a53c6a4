"""Training end to end on real generated scenes: every ablation cell, the CLI, resume, bad batches,
learning."""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from vmfcontact.checkpoint import build_model
from vmfcontact.train import compose_config, run

ROOT = Path(__file__).resolve().parents[1]
FAST = ["max_steps=4", "pretrain_steps=2", "trainer.check_val_every_n_epoch=100", "logger=none"]


def compose_cfg(overrides, out_dir):
    """The config ``python train.py <overrides>`` would run, with its run directory set to out_dir."""
    return compose_config(overrides, out_dir)


def data_overrides(smoke_data):
    return [f"data.data_dir={smoke_data['id']}", f"data.ood_dir={smoke_data['ood']}", "data.generate=null"]


ABLATION = [
    (e, loss, r)
    for e in ("pointnet2", "pointnext", "spotr")
    for loss in ("cosine", "nll", "bayes")
    for r in (False, True)
]


@pytest.mark.parametrize("encoder,loss,recon", ABLATION)
def test_every_ablation_cell_trains_and_writes_metrics(encoder, loss, recon, smoke_data, tmp_path):
    cfg = compose_cfg(
        [
            "experiment=smoke",
            f"encoder={encoder}",
            f"loss={loss}",
            f"recon={str(recon).lower()}",
            *FAST,
            *data_overrides(smoke_data),
        ],
        tmp_path,
    )
    result = run(cfg)
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["config"] == {**result["config"]}
    assert saved["config"]["encoder"] == encoder
    assert saved["config"]["loss"] == loss
    assert saved["config"]["recon"] is recon
    assert saved["global_step"] == 4
    for split in ("val", "test", "ood"):
        assert split in saved
        keys = set(saved[split])
        assert {"one_minus_cos", "angle_deg", "ausc_al", "ause_al", "score_ap", "width_mae"} <= keys
        # epistemic and total uncertainty exist only where a flow gives evidence (the Bayesian loss)
        assert ({"ausc_ep", "ause_ep", "ausc_total", "ause_total", "log_evidence"} <= keys) == (
            loss == "bayes"
        )
    v = saved["test"]["one_minus_cos"]
    assert v is None or 0.0 <= v <= 2.0
    ckpt = torch.load(tmp_path / "checkpoints" / "last.ckpt", weights_only=False)
    assert ckpt["global_step"] == 4
    assert ckpt["vmfcontact_config"]["recon"] is recon
    model, _ = build_model(cfg)
    assert (model.flow is not None) == (loss == "bayes")
    assert (model.folding is not None) == recon


def test_cli_runs_the_smoke_experiment(smoke_data, tmp_path):
    env = {**os.environ, "WANDB_MODE": "offline", "WANDB_SILENT": "true"}
    cmd = [
        sys.executable,
        "train.py",
        "experiment=smoke",
        "encoder=pointnext",
        "loss=bayes",
        "recon=true",
        "max_steps=4",
        "pretrain_steps=2",
        *data_overrides(smoke_data),
        f"hydra.run.dir={tmp_path}",
    ]
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["global_step"] == 4
    assert math.isfinite(saved["val"]["log_evidence"])
    assert 0.0 <= saved["val"]["log_evidence_at_max"] <= 1.0  # the module passes its flow's clamp on
    assert list((tmp_path / "wandb").glob("offline-run-*")), "the default logger is wandb, offline"
    assert list((tmp_path / "plots").glob("sparsification_step*.png"))
    # the smoke preset has no progress bar: one status line per 5% of the steps instead
    out = proc.stdout + proc.stderr
    assert "[vmfcontact] step 4/4  loss " in out
    assert "steps/s  eta " in out
    # each Lightning log line once, through Hydra's handlers (console and the run's train.log)
    assert out.count("`Trainer.fit` stopped: `max_steps=4` reached.") == 1
    assert "`Trainer.fit` stopped" in (tmp_path / "train.log").read_text()
    # a bad key is named
    bad = subprocess.run(
        [sys.executable, "train.py", "experiment=smoke", "loss.weigths.width=3"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert bad.returncode != 0
    assert "weigths" in bad.stderr


def test_resume_continues_from_the_saved_step(smoke_data, tmp_path):
    base = [
        "experiment=smoke",
        "encoder=pointnet2",
        "loss=nll",
        *data_overrides(smoke_data),
        "logger=none",
        "trainer.check_val_every_n_epoch=100",
        "pretrain_steps=2",
    ]
    first = run(compose_cfg([*base, "max_steps=4"], tmp_path))
    assert first["global_step"] == 4
    assert first["start_step"] == 0
    second = run(compose_cfg([*base, "max_steps=8", "ckpt_path=last"], tmp_path))
    assert second["start_step"] == 4
    assert second["global_step"] == 8


def test_nan_batches_are_caught_with_a_clear_message(smoke_data, tmp_path):
    from vmfcontact.data.datamodule import SceneDataset, collate_scenes, scene_files
    from vmfcontact.lit import VmfContactModule

    cfg = compose_cfg(
        ["experiment=smoke", "encoder=pointnext", "loss=bayes", *data_overrides(smoke_data)], tmp_path
    )
    model, objective = build_model(cfg)
    module = VmfContactModule(model, objective)
    ds = SceneDataset(scene_files(smoke_data["id"])[:2], num_points=2048, num_gt_points=1024)
    batch = collate_scenes([ds[0], ds[1]])
    bad = {**batch, "points": batch["points"].clone()}
    bad["points"][0, 5, 1] = float("nan")
    with pytest.raises(ValueError, match="xyz"):
        module.training_step(bad, 0)
    with torch.no_grad():
        model.heads.width[-1].bias.fill_(float("nan"))  # a head that has diverged
    with pytest.raises(FloatingPointError, match="non-finite training loss.*width"):
        module.training_step(batch, 0)


def test_a_view_of_an_empty_table_batches_and_trains_beside_others(smoke_data, tmp_path):
    """A pile whose objects all rolled out of the workspace (2 of 960 views of 480 household piles): the view
    batches with others, none of its contacts gets a reconstruction patch, and a training step with the
    reconstruction head is finite."""
    from vmfcontact.data.datamodule import SceneDataset, collate_scenes, scene_files
    from vmfcontact.data.scene import load_scene, save_scene
    from vmfcontact.data.targets import surface_patches
    from vmfcontact.lit import VmfContactModule

    src = scene_files(smoke_data["id"])[:2]
    d = load_scene(src[0])
    d.point_object_ids = np.full_like(d.point_object_ids, -1)
    for key in ("gt_points", "gt_normals", "gt_object_ids", "object_poses"):
        setattr(d, key, getattr(d, key)[:0])
    for key in ("contacts", "baselines", "approaches", "widths", "scores", "object_ids"):
        setattr(d, f"grasp_{key}", getattr(d, f"grasp_{key}")[:0])
    d.meta["object_names"] = []
    save_scene(tmp_path / "scene_000000_v00.npz", d)
    assert len(load_scene(tmp_path / "scene_000000_v00.npz").gt_points) == 0  # a valid file

    ds = SceneDataset([tmp_path / "scene_000000_v00.npz", src[1]], num_points=2048, num_gt_points=1024)
    batch = collate_scenes([ds[0], ds[1]])
    assert batch["gt_points"].shape == (2, 1024, 3)
    _, mask = surface_patches(batch["points"][:, :256], batch["gt_points"])
    assert not mask[0].any() and mask[1].any()
    cfg = compose_cfg(
        ["experiment=smoke", "encoder=pointnext", "loss=bayes", "recon=true", *data_overrides(smoke_data)],
        tmp_path,
    )
    model, objective = build_model(cfg)
    loss = VmfContactModule(model, objective).training_step(batch, 0)
    assert torch.isfinite(loss)


def _fixed_batches(smoke_data):
    from vmfcontact.data.datamodule import SceneDataset, collate_scenes, scene_files

    torch.manual_seed(0)  # the point subsets
    train = collate_scenes([SceneDataset(scene_files(smoke_data["id"])[:2], 2048, 2048)[i] for i in range(2)])
    ood = collate_scenes([SceneDataset(scene_files(smoke_data["ood"]), 2048, 2048)[i] for i in range(2)])
    return train, ood


def _fit(overrides, batch, steps, tmp_path):
    """A module trained on one fixed batch for ``steps`` steps (plain loop, same steps as the Trainer's)."""
    from vmfcontact.lit import VmfContactModule

    torch.manual_seed(0)
    cfg = compose_cfg(["experiment=smoke", "encoder=pointnext", "optim.lr=3e-3", *overrides], tmp_path)
    model, objective = build_model(cfg)
    module = VmfContactModule(model, objective, lr=cfg.optim.lr, flow_lr=cfg.optim.flow_lr, scheduler="none")
    opt = module.configure_optimizers()
    for step in range(steps):
        loss = module.step_loss(batch, step)[0]
        opt.zero_grad()
        loss.backward()
        opt.step()
        if model.flow is not None:
            model.flow.update_lipschitz(5)
    return module.eval()


def _evaluate(module, batch):
    with torch.no_grad():
        _, _, out, t = module.step_loss(batch)
    err = float((1 - (out.direction * t.baseline).sum(-1))[t.matched].mean())
    return err, out


def test_learning_drives_the_error_down(smoke_data, tmp_path):
    """On 2 fixed scenes, 100 steps take 1 - cos (eval mode) from ~1 (random) to below 0.3."""
    batch, _ = _fixed_batches(smoke_data)
    before, _ = _evaluate(_fit(["loss=cosine"], batch, 0, tmp_path), batch)
    after, _ = _evaluate(_fit(["loss=cosine"], batch, 100, tmp_path), batch)
    print(f"1 - cos: {before:.3f} before, {after:.3f} after 100 steps")
    assert before > 0.6, (before, after)
    assert after < 0.3, (before, after)


def test_nll_and_bayesian_means_learn_as_fast_as_the_cosine_one(smoke_data, tmp_path):
    """60 steps on 2 fixed scenes: with the default ``loss.mean_loss=cosine`` the NLL and Bayesian models'
    mean error (1 - cos of the likelihood mean) is within 10% of the cosine model's, and the NLL model's
    concentration still learns (it rises from its initial ~2.2 on these clean targets). The joint (paper) NLL
    is printed for comparison."""
    batch, _ = _fixed_batches(smoke_data)
    STEPS = 60

    def mean_error(overrides):
        module = _fit(overrides, batch, STEPS, tmp_path)
        with torch.no_grad():
            _, _, out, t = module.step_loss(batch)
        return float((1 - (out.baseline * t.baseline).sum(-1))[t.matched].mean()), float(
            out.kappa[t.matched].median()
        )

    cosine, _ = mean_error(["loss=cosine"])
    nll, nll_kappa = mean_error(["loss=nll"])
    bayes, bayes_kappa = mean_error(["loss=bayes", "pretrain_steps=40"])
    joint, joint_kappa = mean_error(["loss=nll", "loss.mean_loss=joint"])
    print(
        f"1 - cos of the mean after {STEPS} steps: cosine {cosine:.3f}, nll {nll:.3f} (kappa "
        f"{nll_kappa:.1f}), "
        f"bayes {bayes:.3f} (kappa {bayes_kappa:.1f}), nll joint {joint:.3f} (kappa {joint_kappa:.1f})"
    )
    assert nll <= 1.1 * cosine, (cosine, nll, bayes)
    assert bayes <= 1.1 * cosine, (cosine, nll, bayes)
    assert nll_kappa > 3.0, nll_kappa


# the paper configuration's flow (experiment=cpu_paper's choices, small): the residual flow on the whole
# features, the evidence's gradient into the encoder, the density fit on detached features, a whitened latent
PAPER_FLOW = [
    "flow=residual_truncated",
    "flow.latent_dim=null",
    "flow.num_blocks=2",
    "flow.hidden_dim=64",
    "flow.detach_input=false",
    "flow.evidence_gradient=true",
    "flow.evidence_log_det_gradient=false",
    "flow.normalization=whiten",
    "flow.latent_noise=0.1",
    "flow.log_evidence_range=[-30.0,40.0]",
    "loss.mean_loss=joint",
]


@pytest.mark.parametrize("flow", [[], PAPER_FLOW], ids=["default_flow", "paper_flow_whitened"])
def test_bayesian_evidence_is_higher_on_training_scenes_than_ood(flow, smoke_data, tmp_path):
    """40 NLL pre-training steps, then 200 Bayesian steps (flow lr 1e-2): mean log-evidence on the objects
    of the training scenes exceeds that on the objects of out-of-distribution scenes by > 1 nat, with the
    default flow and with the paper configuration's (whose evidence must also stay below its clamp)."""
    batch, ood = _fixed_batches(smoke_data)
    module = _fit(["loss=bayes", "pretrain_steps=40", "optim.flow_lr=1e-2", *flow], batch, 240, tmp_path)

    def object_evidence(b):
        out = _evaluate(module, b)[1]
        on_object = torch.gather(b["point_object_ids"], 1, out.index) >= 0
        return float(out.log_evidence[on_object].mean())

    ev_id, ev_ood = object_evidence(batch), object_evidence(ood)
    print(f"log-evidence on objects: training scenes {ev_id:.2f}, OOD scenes {ev_ood:.2f}")
    assert ev_id > ev_ood + 1.0, (ev_id, ev_ood)
    hi = module.model.flow.log_evidence_range[1]
    assert ev_id < hi - 1.0, (ev_id, hi)  # not tied at the clamp


def test_evidence_at_the_matched_contacts_only_gives_the_full_loss_and_gradients(smoke_data, tmp_path):
    """Training with a density fit of its own (the paper configuration's): the first flow pass at the
    matched contacts only gives the loss and every gradient of a pass over all contacts."""
    from vmfcontact.lit import VmfContactModule

    batch, _ = _fixed_batches(smoke_data)
    flow = ["flow.detach_input=false", "flow.evidence_gradient=true"]  # detach_loss_input: true by default
    cfg = compose_cfg(
        ["experiment=smoke", "encoder=pointnext", "loss=bayes", "flow=autoregressive", *flow], tmp_path
    )
    torch.manual_seed(0)
    model, objective = build_model(cfg)
    module = VmfContactModule(model, objective).train()
    step = cfg.pretrain_steps + 1  # the flow is active
    results = {}
    for on_matched in (False, True):
        module.evidence_on_matched = on_matched
        module.zero_grad()
        torch.manual_seed(1)  # the same dropout masks and subset draws
        loss, parts, out, t = module.step_loss(batch, step)
        loss.backward()
        grads = {n: p.grad.clone() for n, p in module.named_parameters() if p.grad is not None}
        results[on_matched] = loss.detach(), parts, out, t, grads
    (l0, p0, o0, t0, g0), (l1, p1, o1, t1, g1) = results[False], results[True]
    matched = t1.matched
    assert torch.equal(matched, t0.matched) and 0 < int(matched.sum()) < matched.numel()
    assert torch.isfinite(o0.log_density).all()
    assert torch.isnan(o1.log_density[~matched]).all()  # the sparse pass did run
    torch.testing.assert_close(o1.log_evidence[matched], o0.log_evidence[matched])
    torch.testing.assert_close(l1, l0)
    assert set(p1) == set(p0) and all(torch.allclose(p1[k], p0[k], atol=1e-6) for k in p0)
    assert set(g1) == set(g0) and any(n.startswith("model.flow") for n in g1)
    for n in g0:
        torch.testing.assert_close(g1[n], g0[n], rtol=1e-4, atol=1e-6, msg=n)
    module.eval()  # evaluation: every contact's evidence
    with torch.no_grad():
        assert torch.isfinite(module.step_loss(batch, step)[2].log_density).all()


def test_finite_gradient_check_is_exact(tmp_path):
    """The fused check raises for a NaN or inf gradient, names the parameter, and lets huge finite ones pass
    (whose L1 norm overflows: the exact per-parameter test decides)."""
    from vmfcontact.lit import VmfContactModule

    cfg = compose_cfg(["experiment=smoke", "encoder=pointnext", "loss=bayes", "logger=none"], tmp_path)
    module = VmfContactModule(*build_model(cfg))
    params = dict(module.named_parameters())
    for p in params.values():
        p.grad = torch.ones_like(p)
    module.on_before_optimizer_step(None)
    name = next(n for n, p in params.items() if p.numel() > 4)
    params[name].grad.fill_(3e38)
    module.on_before_optimizer_step(None)
    for bad in (float("nan"), float("inf")):
        params[name].grad.view(-1)[3] = bad
        with pytest.raises(FloatingPointError, match=name.replace(".", r"\.")):
            module.on_before_optimizer_step(None)


def test_scene_cache_gives_the_same_items(smoke_data):
    """The in-memory scene cache changes nothing in what the dataset returns (same seed, same item)."""
    from vmfcontact.data.datamodule import SceneDataset, scene_files

    files = scene_files(smoke_data["id"])[:2]
    plain = SceneDataset(files, num_points=512, num_gt_points=256, rotate=True, jitter=0.001)
    cached = SceneDataset(files, num_points=512, num_gt_points=256, rotate=True, jitter=0.001, cache=True)
    for epoch in range(2):
        for i in range(2):
            torch.manual_seed(10 * epoch + i)
            a = plain[i]
            torch.manual_seed(10 * epoch + i)
            b = cached[i]
            assert a.keys() == b.keys()
            assert all(torch.equal(a[k], b[k]) for k in a)
    assert sorted(cached.cache) == [0, 1]
