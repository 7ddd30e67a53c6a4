"""Shared test settings: pinned threads (2-core CI machines), headless plotting, offline wandb."""

import functools
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("WANDB_MODE", "offline")
os.environ.setdefault("WANDB_SILENT", "true")

import pytest
import torch

# One thread by default: the training tests' outcomes depend on the order of float reductions, so a file run
# alone must see the same thread count as the whole suite (a module that set 1 thread at import used to
# change it for every test after collection). VMFCONTACT_TEST_THREADS=2 runs the suite on both cores.
torch.set_num_threads(int(os.environ.get("VMFCONTACT_TEST_THREADS", "1")))


@pytest.fixture
def generator() -> torch.Generator:
    """A seeded CPU generator, fresh for each test."""
    return torch.Generator().manual_seed(0)


def sim_config(option: str = "small") -> dict:
    """``conf/sim/<option>.yaml`` as the generator composes it (``python -m vmfcontact.generate
    sim=<option>``)."""
    from vmfcontact.data.datamodule import sim_settings

    return sim_settings(option)


@pytest.fixture(scope="session")
def smoke_data(tmp_path_factory):
    """Small real datasets made by the pybullet generator (``sim=small``, the smoke preset's):
    ``{"id": dir (8 scenes), "ood": dir (2 scenes)}``."""
    from vmfcontact.data.datamodule import ensure_dataset

    root = tmp_path_factory.mktemp("scenes")
    sim = sim_config("small")
    return {
        "id": ensure_dataset(root / "everyday", 8, "everyday", 0, sim),
        "ood": ensure_dataset(root / "blobs", 2, "blobs", 1, sim),
    }


@pytest.fixture(scope="session")
def smoke_ckpt(smoke_data, tmp_path_factory):
    """A checkpoint of the smoke preset (PointNeXt, Bayesian loss, reconstruction, 30 steps) trained on
    ``smoke_data``."""
    from test_train import compose_cfg, data_overrides

    from vmfcontact.train import run

    out = tmp_path_factory.mktemp("smoke_run")
    cfg = compose_cfg(
        [
            "experiment=smoke",
            "encoder=pointnext",
            "loss=bayes",
            "recon=true",
            "logger=none",
            "run_test=false",
            "trainer.check_val_every_n_epoch=100",
            *data_overrides(smoke_data),
        ],
        out,
    )
    run(cfg)
    return out / "checkpoints" / "last.ckpt"


# ------------------------------------------------------------------------------ CLIs run as a user would
ROOT = Path(__file__).resolve().parents[1]


@functools.cache
def benchmark(name: str):
    """The module ``benchmarks/<name>.py`` (not a package: loaded from its file, once)."""
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def cli(module_or_script, *args, cwd=ROOT, timeout=300):
    """Run ``python -m module`` (or a script path) with ``args`` in ``cwd``; the completed process."""
    cmd = [
        sys.executable,
        *(["-m", module_or_script] if not module_or_script.endswith(".py") else [module_or_script]),
        *args,
    ]
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout)


def assert_one_line_error(proc, *needles):
    """Non-zero exit, no traceback, and one error line naming each needle."""
    assert proc.returncode != 0, proc.stdout[-2000:]
    assert "Traceback" not in proc.stderr, proc.stderr[-3000:]
    assert "Error executing job" not in proc.stderr, proc.stderr[-3000:]
    err = [ln for ln in proc.stderr.splitlines() if "error:" in ln]
    assert len(err) == 1, proc.stderr[-3000:]
    for n in needles:
        assert n in err[0], err[0]
