"""Training runs that stop: kill -9 and resume equals an uninterrupted run; bad options and inputs fail up
front."""

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from test_train import compose_cfg, data_overrides

from vmfcontact.checkpoint import AtomicCheckpointIO
from vmfcontact.data.datamodule import ResumableSampler, SceneDataModule
from vmfcontact.data.scene import SceneFileError
from vmfcontact.train import TrainConfigError, run

ROOT = Path(__file__).resolve().parents[1]
# 4 training scenes in batches of 2: 2 steps an epoch; checkpoints every 3 steps land mid-epoch (3) and at an
# epoch's end (6); validation every 3 epochs; the flow joins at step 4
RECIPE = [
    "experiment=smoke",
    "encoder=pointnet2",
    "loss=bayes",
    "logger=csv",
    "trainer.log_every_n_steps=1",
    "trainer.check_val_every_n_epoch=3",
    "max_steps=10",
    "pretrain_steps=4",
    "checkpoint_every=3",
    "run_test=true",
]


def _train_cmd(smoke_data, run_dir, *extra):
    return [
        sys.executable,
        "train.py",
        *RECIPE,
        *data_overrides(smoke_data),
        f"hydra.run.dir={run_dir}",
        *extra,
    ]


def _logged(run_dir: Path) -> dict[tuple[int, str], str]:
    """Every value the CSV logger wrote, by (step, key), over all the run's versions (a resume adds one)."""
    rows = {}
    for f in sorted(run_dir.glob("csv/version_*/metrics.csv")):
        for r in csv.DictReader(f.open()):
            rows.update({(int(r["step"]), k): v for k, v in r.items() if v != "" and k != "step"})
    return rows


def test_kill_9_then_resume_is_bit_identical_to_an_uninterrupted_run(smoke_data, tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    whole, killed = tmp_path / "whole", tmp_path / "killed"
    proc = subprocess.run(
        _train_cmd(smoke_data, whole), cwd=ROOT, env=env, capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0, proc.stderr[-3000:]

    p = subprocess.Popen(
        _train_cmd(smoke_data, killed),
        cwd=ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    last = killed / "checkpoints" / "last.ckpt"
    deadline = time.time() + 300
    while not last.exists() and p.poll() is None and time.time() < deadline:
        time.sleep(0.01)
    p.send_signal(signal.SIGKILL)
    p.wait()
    assert p.returncode == -signal.SIGKILL, "the run finished before it could be killed"
    step = torch.load(last, weights_only=True)["global_step"]
    assert 0 < step < 10
    partial = last.with_name("last.ckpt.tmp-99999")  # what a kill during a checkpoint write leaves
    partial.write_bytes(b"PK\x03\x04 partial")

    proc = subprocess.run(
        _train_cmd(smoke_data, killed, "ckpt_path=last"),
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert not partial.exists()
    assert not list(killed.rglob("*.tmp-*"))
    a, b = json.loads((whole / "metrics.json").read_text()), json.loads((killed / "metrics.json").read_text())
    assert b["start_step"] == step
    assert b["global_step"] == a["global_step"] == 10
    for split in ("val", "test", "ood"):
        assert a[split] == b[split], split  # bit-identical final metrics
    la, lb = _logged(whole), _logged(killed)
    train_losses = {k: v for k, v in la.items() if k[1] == "train/loss"}
    assert len(train_losses) == 10
    assert {k: la.get(k) for k in lb} == lb  # every value the two logs share is bit-identical, step by step
    # the resumed part is complete; the only rows that may be missing are those of the step the kill cut off
    # (Lightning writes last.ckpt before it logs that step, and the test kills as soon as the file appears)
    missing = {k for k in la if k not in lb}
    assert {s for s, _ in missing} <= {step - 1}, sorted(missing)
    assert {k for k in la if k[0] >= step} <= set(lb)


def test_the_sampler_continues_mid_epoch_where_it_stopped():
    s = ResumableSampler(5, 2, seed=3, start_step=lambda: 0)
    stream = [list(s)] + [list(ResumableSampler(5, 2, 3, start_step=lambda e=e: 3 * e)) for e in (1, 2)]
    assert sorted(i for i, _ in stream[0]) == list(range(5))
    assert {e for _, e in stream[0]} == {0}
    assert stream[1] == [(int(i), 1) for i in s.permutation(1)]  # step 3: epoch 1 starts
    resumed = list(ResumableSampler(5, 2, 3, start_step=lambda: 4))  # step 4: batch 1 of epoch 1
    assert resumed == stream[1][2:]
    assert s.permutation(0).tolist() != s.permutation(1).tolist()


def test_a_checkpoint_write_that_fails_leaves_the_previous_one(tmp_path, monkeypatch):
    io = AtomicCheckpointIO()
    path = tmp_path / "last.ckpt"
    io.save_checkpoint({"global_step": 1}, path)

    def crash(obj, f):
        f.write(b"half a checkpoint")
        raise KeyboardInterrupt

    monkeypatch.setattr(torch, "save", crash)
    with pytest.raises(KeyboardInterrupt):
        io.save_checkpoint({"global_step": 2}, path)
    monkeypatch.undo()
    assert io.load_checkpoint(path)["global_step"] == 1
    assert list(tmp_path.iterdir()) == [path]


@pytest.mark.parametrize(
    "override,match",
    [
        ("max_steps=-1", "max_steps must be an integer >= 1"),
        ("data.batch_size=0", "data.batch_size must be"),
        ("checkpoint_every=0", "checkpoint_every"),
        ("ckpt_path=/nonexistent/last.ckpt", "no such checkpoint file"),
    ],
)
def test_bad_training_options_are_named_before_anything_runs(smoke_data, tmp_path, override, match):
    cfg = compose_cfg(["experiment=smoke", "logger=none", *data_overrides(smoke_data), override], tmp_path)
    with pytest.raises(TrainConfigError, match=match):
        run(cfg)
    assert not (tmp_path / "checkpoints").exists()


def test_missing_or_foreign_inputs_are_named(smoke_data, tmp_path):
    from vmfcontact.checkpoint import CheckpointError

    base = ["experiment=smoke", "encoder=pointnet2", "loss=nll", "logger=none", "max_steps=2"]
    (tmp_path / "empty").mkdir()
    for d, match in ((tmp_path / "missing", "does not exist"), (tmp_path / "empty", "no scene files")):
        with pytest.raises(FileNotFoundError, match=match):
            run(compose_cfg([*base, f"data.data_dir={d}", "data.generate=null"], tmp_path / "r"))
    foreign = (
        ROOT / "results" / "cpu_runs" / "cpu" / "checkpoints" / "last.ckpt"
    )  # a PointNeXt of other widths
    with pytest.raises(CheckpointError, match=f"{foreign} is of another model"):
        run(compose_cfg([*base, *data_overrides(smoke_data), f"ckpt_path={foreign}"], tmp_path / "r"))


def test_bad_scene_files_are_found_up_front_or_skipped_with_a_warning(smoke_data, tmp_path, capsys):
    d = tmp_path / "scenes"
    shutil.copytree(smoke_data["id"], d)
    files = sorted(d.glob("scene_*.npz"))
    shutil.copy(files[0], d / "scene_copy.npz")  # not a scene name: ignored with a warning
    bad = files[-1]
    bad.write_bytes(bad.read_bytes()[:5000])
    kw = dict(
        num_points=256, num_gt_points=256, batch_size=2, val_fraction=0.25, test_fraction=0.25, num_workers=0
    )
    dm = SceneDataModule(str(d), **kw)
    with pytest.raises(SceneFileError, match=f"{bad}: truncated"):
        dm.setup("fit")
    dm = SceneDataModule(str(d), on_bad_file="skip", **kw)
    dm.setup("fit")
    err = capsys.readouterr().err
    assert f"skipping bad scene file: {bad}" in err
    assert "ignoring" in err
    assert "scene_copy.npz" in err
    used = dm.splits["train"] + dm.splits["val"]
    assert bad not in used
    assert d / "scene_copy.npz" not in used
    assert len(used) == len(files) - 1 - len(dm.splits["test"])


def test_train_cli_errors_are_one_line(smoke_data, tmp_path):
    d = tmp_path / "scenes"
    shutil.copytree(smoke_data["id"], d)
    bad = sorted(d.glob("scene_*.npz"))[2]
    bad.write_bytes(bad.read_bytes()[:3000])
    for args, needle in (
        ([f"data.data_dir={d}", "data.generate=null", "data.ood_dir=null"], str(bad)),
        ([*data_overrides(smoke_data), "data.batch_size=0"], "data.batch_size"),
    ):
        proc = subprocess.run(
            [
                sys.executable,
                "train.py",
                "experiment=smoke",
                "logger=none",
                *args,
                f"hydra.run.dir={tmp_path / 'run'}",
            ],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert proc.returncode == 1, proc.stderr[-3000:]
        assert "Traceback" not in proc.stderr, proc.stderr[-3000:]
        lines = [ln for ln in proc.stderr.splitlines() if "error:" in ln]
        assert len(lines) == 1, proc.stderr[-3000:]
        assert needle in lines[0], proc.stderr[-3000:]
