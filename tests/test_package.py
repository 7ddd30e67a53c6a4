"""The installable package: a wheel built from the checkout, installed outside it (not editable), runs every
CLI from another folder with its configs (``vmfcontact/conf``, package data)."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """``(site, elsewhere, env)``: the wheel installed into ``site`` (``pip install --target``), an empty
    working folder outside the checkout, and an environment whose ``PYTHONPATH`` is ``site`` only."""
    tmp = tmp_path_factory.mktemp("package")
    source = tmp / "source"  # a copy: the build's build/ and egg-info stay out of the checkout
    source.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, source / name)
    shutil.copytree(ROOT / "src", source / "src", ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "--no-input"]
    subprocess.run(
        [*pip, "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(tmp / "wheel"), "."],
        cwd=source,
        check=True,
        capture_output=True,
    )
    wheels = sorted((tmp / "wheel").glob("vmfcontact-*.whl"))
    assert len(wheels) == 1
    site = tmp / "site"
    subprocess.run(
        [*pip, "install", "--no-deps", "--target", str(site), str(wheels[0])], check=True, capture_output=True
    )
    elsewhere = tmp / "elsewhere"
    elsewhere.mkdir()
    env = {**os.environ, "PYTHONPATH": str(site), "WANDB_MODE": "disabled", "OMP_NUM_THREADS": "1"}
    return site, elsewhere, env


def _run(args, installed, timeout=300):
    _, elsewhere, env = installed
    return subprocess.run(
        [sys.executable, *args], cwd=elsewhere, env=env, capture_output=True, text=True, timeout=timeout
    )


def test_the_wheel_holds_the_configs_and_is_the_package_imported(installed):
    site, _, _ = installed
    assert (site / "vmfcontact" / "conf" / "train.yaml").is_file()
    assert (site / "vmfcontact" / "conf" / "encoder_scale" / "pointnext_tiny.yaml").is_file()
    r = _run(["-c", "import vmfcontact; print(vmfcontact.__file__); print(vmfcontact.CONF_DIR)"], installed)
    assert r.returncode == 0, r.stderr
    module_file, conf_dir = r.stdout.split()
    assert Path(module_file).is_relative_to(site)
    assert Path(conf_dir) == site / "vmfcontact" / "conf"


@pytest.mark.parametrize(
    "args, expect",
    [
        (["-m", "vmfcontact.train", "--cfg", "job", "experiment=smoke"], "num_points: 2048"),
        ([str(ROOT / "train.py"), "--cfg", "job", "experiment=cpu"], "data_dir: data/cache/cpu_everyday"),
        (["-m", "vmfcontact.generate", "--cfg", "job", "objects=blobs"], "name: blobs"),
        (["-m", "vmfcontact.clear", "--cfg", "job", "rounds=3"], "rounds: 3"),
    ],
)
def test_hydra_clis_compose_their_configs_from_another_folder(installed, args, expect):
    r = _run(args, installed)
    assert r.returncode == 0, r.stderr
    assert expect in r.stdout


@pytest.mark.parametrize(
    "module, expect",
    [
        ("vmfcontact.evaluate", "give ckpt=PATH or run_dir=DIR"),
        ("vmfcontact.predict", "usage: python -m vmfcontact.predict"),
        ("vmfcontact.table", "usage: python -m vmfcontact.table"),
        ("vmfcontact.clear", "policy=model needs ckpt=PATH"),
    ],
)
def test_key_value_clis_start_from_another_folder(installed, module, expect):
    r = _run(["-m", module], installed)
    assert expect in r.stdout + r.stderr


def test_generate_makes_a_small_scene_from_another_folder(installed):
    _, elsewhere, _ = installed
    r = _run(
        ["-m", "vmfcontact.generate", "out_dir=scenes", "num_scenes=1", "sim=small", "progress=false"],
        installed,
    )
    assert r.returncode == 0, r.stderr
    assert "done: 1 scene(s) generated" in r.stdout
    assert (elsewhere / "scenes" / "scene_000000_v00.npz").is_file()
