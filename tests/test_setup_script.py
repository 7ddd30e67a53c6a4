"""scripts/setup.sh's choice of torch build (``--plan``: no network, nothing installed), with a fake venv."""

import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def plan(venv: Path, **env: str) -> dict[str, str]:
    clean = {k: v for k, v in os.environ.items() if not k.startswith("TORCH_")}
    proc = subprocess.run(
        ["bash", str(ROOT / "scripts" / "setup.sh"), "--plan"],
        env={**clean, "VENV": str(venv), **env},
        capture_output=True,
        text=True,
        timeout=60,
    )
    if proc.returncode:
        raise RuntimeError(proc.stderr.strip())
    return dict(line.split("=", 1) for line in proc.stdout.splitlines())


def fake_venv(venv: Path, torch_version: str, cuda: str = "None", stamp: str | None = None) -> Path:
    """A venv whose python reports ``torch.__version__`` and ``torch.version.cuda`` as given."""
    (venv / "bin").mkdir(parents=True, exist_ok=True)
    py = venv / "bin" / "python"
    py.write_text(f"#!/bin/sh\necho '{torch_version} {cuda}'\n")
    py.chmod(0o755)
    if stamp is not None:
        (venv / ".vmfcontact-setup").write_text(stamp + "\n")
    return venv


def test_default_is_the_cpu_build_and_a_fresh_venv_installs(tmp_path):
    p = plan(tmp_path / "none")
    assert p["variant"] == "cpu"
    assert p["index_url"] == "https://download.pytorch.org/whl/cpu"
    assert (
        p["index_mode"] == "fallback"
    )  # pip's configured indices first (a mirror or wheel folder), then that index
    assert p["spec"] == "torch==2.13.0+cpu"
    assert p["installed"] == "none"
    assert p["action"] == "install"


def test_an_unchanged_setup_is_kept_and_a_new_variant_reinstalls(tmp_path):
    venv = tmp_path / "venv"
    stamp = plan(venv)["stamp"]
    fake_venv(venv, "2.13.0+cpu", stamp=stamp)
    assert plan(venv)["action"] == "keep"
    cuda = plan(venv, TORCH_VARIANT="cu124")
    # the stamp names the variant, and the spec's local version is not satisfied by the +cpu build
    assert cuda["action"] == "install"
    assert cuda["spec"] == "torch==2.13.0+cu124"
    assert cuda["stamp"] != stamp
    assert cuda["index_url"] == "https://download.pytorch.org/whl/cu124"
    assert plan(venv, TORCH_VERSION="2.14.0")["action"] == "install"


def test_a_cpu_build_is_not_accepted_for_a_cuda_variant_even_with_a_matching_stamp(tmp_path):
    venv = tmp_path / "venv"
    stamp = plan(venv, TORCH_VARIANT="cu124")["stamp"]
    fake_venv(venv, "2.13.0+cpu", stamp=stamp)  # e.g. a later pip run replaced the CUDA build
    assert plan(venv, TORCH_VARIANT="cu124")["action"] == "install"
    fake_venv(venv, "2.13.0+cu124", cuda="12.4")
    assert plan(venv, TORCH_VARIANT="cu124")["action"] == "keep"
    fake_venv(venv, "2.13.0+cu121", cuda="12.1")
    assert plan(venv, TORCH_VARIANT="cu124")["action"] == "install"
    fake_venv(venv, "2.13.0", cuda="12.4")  # PyPI's untagged Linux wheel is a CUDA build
    assert plan(venv, TORCH_VARIANT="cu124")["action"] == "keep"
    fake_venv(venv, "2.13.0", cuda="None")
    assert plan(venv, TORCH_VARIANT="cu124")["action"] == "install"


def test_an_index_url_names_the_variant_and_a_bad_variant_is_one_clear_error(tmp_path):
    p = plan(tmp_path / "v", TORCH_INDEX_URL="https://download.pytorch.org/whl/cu126/")
    assert p["variant"] == "cu126"
    assert p["spec"] == "torch==2.13.0+cu126"
    assert p["index_url"] == "https://download.pytorch.org/whl/cu126/"
    assert p["index_mode"] == "given"
    pypi = plan(tmp_path / "v", TORCH_VARIANT="pypi")
    assert pypi["index_url"] == ""
    assert pypi["spec"] == "torch==2.13.0"
    assert pypi["index_mode"] == "none"
    with pytest.raises(RuntimeError, match="TORCH_VARIANT=cuda12: use cpu, cu<version>"):
        plan(tmp_path / "v", TORCH_VARIANT="cuda12")
