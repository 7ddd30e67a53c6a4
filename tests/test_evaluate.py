"""vmfcontact.evaluate on tiny models trained in-process on real generated scenes."""

import json
import math

import pytest
import torch
from conftest import assert_one_line_error, cli
from test_train import FAST, compose_cfg, data_overrides

from vmfcontact.checkpoint import load_checkpoint
from vmfcontact.evaluate import METRIC_KEYS, evaluate
from vmfcontact.train import run


def _train(loss, recon, smoke_data, out_dir):
    cfg = compose_cfg(
        [
            "experiment=smoke",
            "encoder=pointnet2",
            f"loss={loss}",
            f"recon={recon}",
            *FAST,
            "run_test=false",
            *data_overrides(smoke_data),
        ],
        out_dir,
    )
    run(cfg)
    return out_dir


@pytest.fixture(scope="module")
def runs(smoke_data, tmp_path_factory):
    return {
        "bayes": _train("bayes", "true", smoke_data, tmp_path_factory.mktemp("bayes_run")),
        "cosine": _train("cosine", "false", smoke_data, tmp_path_factory.mktemp("cosine_run")),
    }


def test_bayes_model_has_every_field(runs, smoke_data):
    res = evaluate(run_dir=runs["bayes"])
    saved = json.loads((runs["bayes"] / "eval.json").read_text())
    assert saved == json.loads(json.dumps(res))
    assert saved["config"]["loss"] == "bayes"
    assert saved["config"]["recon"] is True
    assert saved["config"]["encoder"] == "pointnet2"
    assert saved["config"]["global_step"] == 4
    assert saved["test"]["num_scenes"] == 2
    assert saved["ood"]["num_scenes"] == 2  # 8 scenes x 0.25; 2 OOD scenes
    for split in ("test", "ood"):
        assert set(METRIC_KEYS) <= set(saved[split])
        assert math.isfinite(saved[split]["log_evidence"])
        # errors, score AP and sparsification need matched contacts (the smoke OOD blobs may have none)
        has_matches = saved[split]["num_matched"] > 0
        assert has_matches or split == "ood"
        for k in (
            "one_minus_cos",
            "score_ap",
            "ausc_al",
            "ause_al",
            "ausc_ep",
            "ause_ep",
            "ausc_total",
            "ause_total",
        ):
            assert (saved[split][k] is not None) == has_matches, (split, k)
        if has_matches:
            assert 0.0 <= saved[split]["one_minus_cos"] <= 2.0
            assert 0.0 <= saved[split]["angle_deg"] <= 180.0
            assert (
                saved[split]["ausc_al"] >= saved[split]["ause_al"] >= -1e-9
            )  # AUSE = AUSC - oracle area >= 0 ... <= AUSC
    for score in ("epistemic", "aleatoric", "total"):
        det = saved["ood_detection"] if score == "epistemic" else saved["ood_detection"][score]
        for kind, n_id in (("per_scene", 2), ("per_object", None), ("per_contact", None)):
            d = det[kind]
            assert 0.0 <= d["auroc"] <= 1.0, (score, kind)
            assert 0.0 <= d["aupr"] <= 1.0, (score, kind)
            if n_id is not None:
                assert d["num_id"] == n_id
                assert d["num_ood"] == 2
        # objects lie between scenes and contacts in number
        assert det["per_scene"]["num_id"] <= det["per_object"]["num_id"] <= det["per_contact"]["num_id"]
    # the first (only) OOD set is also under ood_sets, by folder name
    ((name, st),) = saved["ood_sets"].items()
    assert st["metrics"] == saved["ood"]
    assert st["ood_detection"] == saved["ood_detection"]
    assert (runs["bayes"] / saved["plots"]["log_evidence"]).read_bytes()[:4] == b"\x89PNG"
    for k in ("al", "ep", "total"):  # the part of the random-to-oracle gap closed: at most 1
        gap, ci = saved["test"][f"gap_{k}"], saved["test"][f"gap_{k}_ci"]
        assert gap is None or gap <= 1.0 + 1e-9
        assert (ci is None) == (gap is None), k  # a gap has its scene-bootstrap interval (2 test scenes here)
        if gap is not None:
            assert None not in ci and ci[0] <= ci[1] <= 1.0 + 1e-9, (k, ci)
    # per contact only contacts on object points count: fewer than all 2 scenes x N' candidates
    assert 0 < saved["ood_detection"]["per_contact"]["num_id"] <= 2 * 2000
    assert (runs["bayes"] / saved["plots"]["test"]).stat().st_size > 1000  # a real PNG
    assert ("ood" in saved["plots"]) == (saved["ood"]["num_matched"] > 0)  # no matched contacts, no curve
    # deterministic: the same numbers again
    again = evaluate(run_dir=runs["bayes"], out=runs["bayes"] / "again.json")
    assert again["test"] == res["test"]
    assert again["ood_detection"] == res["ood_detection"]


def test_cosine_model_has_null_epistemic_fields(runs):
    res = evaluate(ckpt=runs["cosine"] / "checkpoints" / "last.ckpt", batch_size=1)
    assert (runs["cosine"] / "eval.json").is_file()
    for split in ("test", "ood"):
        for k in ("ausc_ep", "ause_ep", "ausc_total", "ause_total", "log_evidence"):
            assert res[split][k] is None, (split, k)
    assert res["test"]["ausc_al"] is not None
    assert res["test"]["score_ap"] is not None  # aleatoric ranking exists without a flow
    for kind in ("per_scene", "per_object", "per_contact"):
        assert res["ood_detection"][kind]["auroc"] is None
        assert res["ood_detection"][kind]["aupr"] is None
        assert (
            res["ood_detection"]["aleatoric"][kind]["auroc"] is not None
        )  # the likelihood's score exists without a flow
    assert "log_evidence" not in res["plots"]


def test_several_ood_sets(runs, smoke_data, tmp_path):
    """A second OOD folder (here the same scenes again) gets its own metrics and detection, equal to the
    first's."""
    res = evaluate(
        run_dir=runs["bayes"], ood_dir=f"{smoke_data['ood']},{smoke_data['ood']}", out=tmp_path / "e.json"
    )
    assert list(res["ood_sets"]) == ["ood", "ood1"]  # same folder name twice: numbered
    a, b = res["ood_sets"]["ood"], res["ood_sets"]["ood1"]
    assert a["metrics"]["num_scenes"] == b["metrics"]["num_scenes"] == 2
    assert a == {
        **b,
        "dir": a["dir"],
    }  # each set is sampled from the same seed: identical folders, identical numbers
    with pytest.raises(FileNotFoundError, match="no_such_ood"):
        evaluate(
            run_dir=runs["bayes"],
            ood_dir=f"{smoke_data['ood']},{tmp_path / 'no_such_ood'}",
            out=tmp_path / "f.json",
        )


def test_log_evidence_range_reclamps_the_evidence(runs, tmp_path):
    """log_evidence_range evaluates with another clamp: the mean log m of the test contacts is at most the new
    upper end (and moves from the stored clamp's), the range is recorded; a range the exact posterior update
    cannot take, or a model without a flow, is refused."""
    base = evaluate(run_dir=runs["bayes"], out=tmp_path / "a.json")
    lo = base["test"]["log_evidence"] - 1.0
    low = evaluate(run_dir=runs["bayes"], out=tmp_path / "b.json", log_evidence_range=(lo - 1.0, lo))
    assert low["test"]["log_evidence"] <= lo + 1e-5
    assert low["test"]["log_evidence"] < base["test"]["log_evidence"]
    assert low["config"]["log_evidence_range"] == [lo - 1.0, lo]
    # the fraction of contacts at the clamp's upper end: every one of them below every contact's log m
    assert 0.0 <= base["test"]["log_evidence_at_max"] < low["test"]["log_evidence_at_max"] <= 1.0
    floor = evaluate(run_dir=runs["bayes"], out=tmp_path / "f.json", log_evidence_range=(-1001.0, -1000.0))
    assert floor["test"]["log_evidence_at_max"] == 1.0
    assert floor["test"]["log_evidence"] == pytest.approx(-1000.0)
    assert base["config"]["log_evidence_range"] == [-30.0, 30.0]
    with pytest.raises(ValueError, match="44"):
        evaluate(run_dir=runs["bayes"], out=tmp_path / "c.json", log_evidence_range=(-30.0, 60.0))
    with pytest.raises(ValueError, match="flow"):
        evaluate(run_dir=runs["cosine"], out=tmp_path / "d.json", log_evidence_range=(-30.0, 40.0))
    assert base["config"]["stage_density"] is False
    with pytest.raises(ValueError, match="no stage density"):  # the ablation needs a model with one
        evaluate(run_dir=runs["bayes"], out=tmp_path / "e.json", stage_density=False)


def test_evaluation_prints_its_progress(runs, tmp_path, capsys):
    """A status line per set as it goes; the last one counts every scene of the set."""
    res = evaluate(run_dir=runs["bayes"], out=tmp_path / "p.json", batch_size=1)
    lines = [x for x in capsys.readouterr().out.splitlines() if x.startswith("[vmfcontact.evaluate] test:")]
    assert lines
    assert f" {res['test']['num_scenes']}/{res['test']['num_scenes']} scenes" in lines[-1]


def test_evaluation_builds_no_autograd_graph(runs, tmp_path, monkeypatch):
    """Every forward pass of an evaluation runs with gradients off (no graph kept per batch)."""
    import vmfcontact.evaluate as ev

    grad_on: list[bool] = []
    real = ev.load_checkpoint

    def load_and_watch(*args, **kwargs):
        model, *rest = real(*args, **kwargs)
        model.register_forward_hook(lambda *_: grad_on.append(torch.is_grad_enabled()))
        return (model, *rest)

    monkeypatch.setattr(ev, "load_checkpoint", load_and_watch)
    evaluate(run_dir=runs["bayes"], out=tmp_path / "g.json")
    assert grad_on and not any(grad_on)


def test_bad_inputs_name_the_path(runs, tmp_path):
    missing = tmp_path / "nope" / "last.ckpt"
    with pytest.raises(FileNotFoundError, match=str(missing)):
        evaluate(ckpt=missing)
    corrupt = tmp_path / "corrupt.ckpt"
    corrupt.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match=str(corrupt)):
        load_checkpoint(corrupt)
    with pytest.raises(FileNotFoundError, match="no_such_scenes"):
        evaluate(run_dir=runs["cosine"], data_dir=tmp_path / "no_such_scenes", out=tmp_path / "e.json")
    assert_one_line_error(cli("vmfcontact.evaluate", f"ckpt={missing}"), str(missing))


def test_the_splits_of_a_run_are_those_it_trained_on(smoke_data):
    """``SceneDataModule.of_run`` (used by evaluate and the benchmarks) makes the same split as the
    DataModule the run trained with, from its data config; folder overrides win; no data_dir is an error."""
    from vmfcontact.data.datamodule import SceneDataModule

    data_cfg = {"data_dir": smoke_data["id"], "val_fraction": 0.25, "test_fraction": 0.25, "split_seed": 3}
    trained = SceneDataModule(smoke_data["id"], None, val_fraction=0.25, test_fraction=0.25, split_seed=3)
    again = SceneDataModule.of_run(data_cfg)
    other = SceneDataModule.of_run({**data_cfg, "split_seed": 4})
    for dm in (trained, again, other):
        dm.setup("fit")
    assert again.splits == trained.splits and "ood" not in again.splits
    assert other.splits["val"] != trained.splits["val"]  # the seed is read, not defaulted
    with_ood = SceneDataModule.of_run({"val_fraction": 0.25}, smoke_data["id"], smoke_data["ood"])
    with_ood.setup("test")
    # test_fraction defaults to 0.1: one of the 8 scenes (one view each)
    assert len(with_ood.splits["ood"]) == 2 and len(with_ood.splits["test"]) == 1
    with pytest.raises(ValueError, match="data_dir"):
        SceneDataModule.of_run({"val_fraction": 0.25})
