"""vmfcontact.table on a fake sweep directory: complete, failed, superseded runs and a missing metric."""

import csv
import io
import json
import os
from pathlib import Path

import pytest
from conftest import assert_one_line_error, cli

from vmfcontact.table import PAPER_TABLE_I, build_table, main, paper_gap_bounds, write_table

ROOT = Path(__file__).resolve().parents[1]


def metrics(encoder, loss, recon, one_minus_cos, ausc_al=30.0, ause_al=5.0, ausc_ep=40.0, ause_ep=20.0):
    """A dict shaped like train.run's metrics.json (ep keys only for the Bayesian loss, as there)."""
    split = {
        "one_minus_cos": one_minus_cos,
        "angle_deg": 40.0,
        "ausc_al": ausc_al,
        "ause_al": ause_al,
        "score_ap": 0.3,
        "width_mae": 0.02,
    }
    if loss == "bayes":
        split |= {
            "ausc_ep": ausc_ep,
            "ause_ep": ause_ep,
            "ausc_total": 35.0,
            "ause_total": 10.0,
            "log_evidence": -4.0,
        }
    return {
        "config": {
            "encoder": encoder,
            "loss": loss,
            "recon": recon,
            "max_steps": 4,
            "pretrain_steps": 2,
            "num_points": 2048,
            "num_contacts": 64,
            "seed": 0,
        },
        "global_step": 4,
        "start_step": 0,
        "seconds": 1.0,
        "checkpoint": "x/last.ckpt",
        "val": dict(split),
        "test": dict(split),
        "ood": {**split, "one_minus_cos": None},
    }


def eval_json(m, auroc, aupr):
    return {
        "config": m["config"],
        "test": m["test"],
        "ood": m["ood"],
        "plots": {},
        "ood_detection": {
            "score": "-log_evidence",
            "per_contact": {"auroc": auroc, "aupr": aupr},
            "per_scene": {"auroc": auroc + 0.01, "aupr": aupr + 0.01},
        },
    }


def write_run(root, name, m=None, ev=None, age=0.0):
    d = root / name
    d.mkdir(parents=True)
    if m is not None:
        (d / "metrics.json").write_text(json.dumps(m))
        t = os.path.getmtime(d / "metrics.json") - age
        os.utime(d / "metrics.json", (t, t))
    if ev is not None:
        (d / "eval.json").write_text(json.dumps(ev))
    return d


@pytest.fixture
def sweep(tmp_path):
    root = tmp_path / "multirun" / "2026-01-01_00-00-00"
    write_run(
        root,
        "pointnet2_cosine_reconFalse",
        metrics("pointnet2", "cosine", False, 0.30, ausc_al=1.0, ause_al=0.1),
    )
    # an older run of the same cell (worse): superseded, listed, not in the table
    write_run(root, "old/pointnet2_cosine_reconFalse", metrics("pointnet2", "cosine", False, 0.05), age=3600)
    write_run(
        root, "pointnet2_nll_reconFalse", metrics("pointnet2", "nll", False, 0.25, ausc_al=28.0, ause_al=4.0)
    )
    m = metrics("pointnet2", "bayes", False, 0.20, ausc_al=26.0, ause_al=4.5, ausc_ep=41.0, ause_ep=21.0)
    write_run(root, "pointnet2_bayes_reconFalse", m, eval_json(m, 0.60, 0.55))
    m = metrics("pointnext", "bayes", True, 0.10, ausc_al=22.0, ause_al=2.0, ausc_ep=33.0, ause_ep=12.0)
    d = write_run(root, "pointnext_bayes_reconTrue", m, eval_json(m, 0.80, 0.70))
    (d / "wandb" / "offline-run-1" / "files").mkdir(parents=True)  # wandb's own config.yaml is not a run
    (d / "wandb" / "offline-run-1" / "files" / "config.yaml").write_text("a: 1\n")
    m = metrics("spotr", "nll", False, 0.15, ausc_al=25.0)
    del m["test"]["ause_al"]  # a metric missing from the file
    write_run(root, "spotr_nll_reconFalse", m)
    write_run(
        root, "spotr_bayes_reconFalse", metrics("spotr", "bayes", False, 0.12, ausc_ep=30.0)
    )  # no eval.json
    crashed = write_run(root, "spotr_bayes_reconTrue")  # crashed: Hydra's .hydra/ but no metrics.json
    (crashed / ".hydra").mkdir()
    (crashed / ".hydra" / "config.yaml").write_text(
        "encoder:\n  _target_: vmfcontact.nn.encoders.SPoTrEncoder\n  out_dim: 32\n"
        "loss:\n  _target_: vmfcontact.objective.GraspObjective\n  baseline: bayes\nrecon: true\n"
    )
    return root, crashed


def _row(t, encoder, loss, recon):
    rows = [r for r in t["rows"] if r[:3] == [encoder, loss, str(recon).lower()]]
    assert len(rows) == 1, (encoder, loss, recon, t["rows"])
    return dict(zip(t["header"], rows[0]))


def test_table_layout_failed_missing_and_best(sweep):
    root, crashed = sweep
    t = build_table(root)
    assert [r[:3] for r in t["rows"]] == [  # encoder, recon, loss in the paper's order
        ["pointnet2", "cosine", "false"],
        ["pointnet2", "nll", "false"],
        ["pointnet2", "bayes", "false"],
        ["pointnext", "bayes", "true"],
        ["spotr", "nll", "false"],
        ["spotr", "bayes", "false"],
    ]
    assert t["num_runs"] == 8
    # the failed run is listed with its path and cell; 18 - 6 cells with a finished run are missing
    assert [(r.path, r.encoder, r.loss, r.recon) for r in t["failed"]] == [(crashed, "spotr", "bayes", True)]
    assert len(t["missing"]) == 12
    assert ("spotr", True, "bayes") in t["missing"]
    assert ("pointnet2", False, "cosine") not in t["missing"]
    assert [r.path.name for r in t["superseded"]] == ["pointnet2_cosine_reconFalse"]
    assert "old" in str(t["superseded"][0].path)
    cos, nll, bay = (
        _row(t, "pointnet2", "cosine", False),
        _row(t, "pointnet2", "nll", False),
        _row(t, "spotr", "nll", False),
    )
    assert cos["1-cos↓"] == "0.300"  # the newer run, not the superseded 0.05
    # "/" = not applicable (cosine: no AL although its file has one; no EP or OOD without the Bayesian loss)
    assert [cos[h] for h in ("AUSC AL↓", "AUSE AL↓", "AUSC EP↓", "AUSE EP↓", "OOD AUROC scene↑")] == ["/"] * 5
    assert nll["AUSC AL↓"] == "28.00"
    assert nll["AUSC EP↓"] == "/"
    assert nll["OOD AUPR contact↑"] == "/"
    assert bay["AUSE AL↓"] == "—"  # missing in the file: "—", not "/"
    assert bay["AUSC AL↓"] == "25.00"
    # a Bayesian run with only metrics.json has no OOD detection: missing, not n/a
    sb = _row(t, "spotr", "bayes", False)
    assert sb["OOD AUROC contact↑"] == "—"
    assert sb["OOD AUPR scene↑"] == "—"
    assert sb["source"] == "metrics.json"
    assert sb["AUSC EP↓"] == "30.00"
    pn = _row(t, "pointnext", "bayes", True)
    assert pn["OOD AUROC contact↑"] == "0.800"
    assert pn["source"] == "eval.json"
    # the paper's values beside ours
    assert pn["paper 1-cos↓"] == "0.083"
    assert pn["paper AUSE EP↓"] == "12.24"
    assert cos["paper AUSC AL↓"] == "/"
    assert PAPER_TABLE_I[("spotr", True, "bayes")] == (0.097, 21.02, 3.0, 28.45, 10.52)
    # best per column: lowest error/AUSC/AUSE (cosine's 1.0 AUSC AL does not count), highest AUROC/AUPR
    col = {h: j - 3 for j, h in enumerate(t["header"])}
    names = [tuple(r[:3]) for r in t["rows"]]
    best = {h: sorted(names[i] for i, j in t["best"] if j == col[h]) for h in t["header"][3:12]}
    assert best["1-cos↓"] == [("pointnext", "bayes", "true")]
    assert best["AUSC AL↓"] == [("pointnext", "bayes", "true")]
    assert best["AUSE AL↓"] == [("pointnext", "bayes", "true")]
    assert best["OOD AUROC contact↑"] == [("pointnext", "bayes", "true")]  # 0.80 > 0.60
    assert best["AUSC EP↓"] == [("spotr", "bayes", "false")]
    assert best["AUSE EP↓"] == [("pointnext", "bayes", "true")]


def test_markdown_and_csv_written(sweep, tmp_path, capsys):
    root, crashed = sweep
    out = tmp_path / "results"
    md = main([f"runs_dir={root}", f"out={out}"])
    assert capsys.readouterr().out.strip() == md.strip()
    assert (out / "table.md").read_text() == md
    assert not list(out.glob("*.tmp"))
    assert "**0.100**" in md
    assert "**0.300**" not in md
    assert str(crashed) in md
    assert "Failed runs (1)" in md
    assert "- spotr loss=bayes recon=true" in md
    assert "Missing grid cells (12 of 18)" in md
    rows = list(csv.reader(io.StringIO((out / "table.csv").read_text())))
    header, body = rows[0], rows[1:]
    assert header[:4] == ["status", "encoder", "loss", "recon"]
    assert len({len(r) for r in rows}) == 1
    by_status = {s: [r for r in body if r[0] == s] for s in ("ok", "failed", "missing")}
    assert len(by_status["ok"]) == 6
    assert len(by_status["failed"]) == 1
    assert len(by_status["missing"]) == 12
    assert by_status["failed"][0][-1] == str(crashed)
    pn = dict(zip(header, next(r for r in body if r[1:4] == ["pointnext", "bayes", "true"])))
    assert pn["1-cos↓"] == "0.100*"
    assert pn["OOD AUROC scene↑"] == "0.810*"
    assert pn["paper 1-cos↓"] == "0.083"
    pb = dict(zip(header, next(r for r in body if r[1:4] == ["pointnet2", "bayes", "false"])))
    assert pb["OOD AUROC scene↑"] == "0.610"
    assert pb["1-cos↓"] == "0.200"
    # default out: the runs directory itself
    write_table(root)
    assert (root / "table.md").is_file()
    assert (root / "table.csv").is_file()


def test_bad_runs_dir_is_named(tmp_path):
    missing = tmp_path / "no_runs_here"
    assert_one_line_error(cli("vmfcontact.table", f"runs_dir={missing}"), str(missing))
    empty = tmp_path / "empty"
    empty.mkdir()
    t = build_table(empty)
    assert t["rows"] == []
    assert len(t["missing"]) == 18
    assert t["failed"] == []


def test_paper_gap_bounds_follow_from_the_table_and_bound_the_gap_fraction():
    """The bound is (R - AUSC) / (R - oracle) at the largest random AUSC the row's mean 1 - cos allows."""
    from vmfcontact.metrics import max_mean_angle_deg

    bounds = paper_gap_bounds()
    assert set(bounds) == {k for k, v in PAPER_TABLE_I.items() if v[1] is not None}  # every row with a kappa
    c, a, ae, e, ee = PAPER_TABLE_I[("pointnext", True, "bayes")]
    b = bounds[("pointnext", True, "bayes")]
    r = 0.95 * max_mean_angle_deg(c)
    assert b["ausc_random_max"] == pytest.approx(r)
    assert b["gap_al_max"] == pytest.approx((r - a) / (r - (a - ae)))
    assert b["gap_ep_max"] == pytest.approx((r - e) / (r - (e - ee)))
    # the random AUSC that would give the epistemic ranking a gap of 0.4 does give 0.4
    rf = b["ausc_random_for_floor_ep"]
    assert (rf - e) / (rf - (e - ee)) == pytest.approx(0.4)
    assert bounds[("pointnext", True, "nll")]["gap_ep_max"] is None
    # what the paper's figures say under this reading: every epistemic ranking is worse than random
    assert all(v["gap_ep_max"] < 0 for v in bounds.values() if v["gap_ep_max"] is not None)
