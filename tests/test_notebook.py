"""Every notebook under notebooks/ executes top to bottom at tiny size (nbclient, a real kernel)."""

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))


def test_the_quickstart_exists():
    assert ROOT / "notebooks" / "quickstart.ipynb" in NOTEBOOKS


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_executes(path, tmp_path, monkeypatch):
    monkeypatch.setenv("VMFCONTACT_QUICKSTART_DIR", str(tmp_path / "work"))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(path, as_version=4)
    # allow_errors: every cell runs and an error is reported below with its cell (execute() would raise first)
    NotebookClient(
        nb,
        timeout=900,
        kernel_name="python3",
        allow_errors=True,
        resources={"metadata": {"path": str(tmp_path)}},
    ).execute()
    errors = [
        (i, o.get("ename"), o.get("evalue"))
        for i, c in enumerate(nb.cells)
        if c.cell_type == "code"
        for o in c.get("outputs", [])
        if o.output_type == "error"
    ]
    assert errors == []
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    if path.name == "quickstart.ipynb":
        text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
        images = [o for o in outputs if o.output_type == "display_data" and "image/png" in o.get("data", {})]
        assert len(images) == 2  # the grasp picture and the clearing strip
        assert "nearest ground truth: median" in text
        assert "pose to execute" in text
        for name in ("model[certainty|top50]", "oracle"):
            line = next(ln for ln in text.splitlines() if ln.strip().startswith(name))
            rate = line.split("success rate ")[1].split(",")[0]
            if name == "model[certainty|top50]" and rate.startswith("n/a"):
                continue  # the notebook's few-step model may propose no collision-free grasp at all
            assert 0.0 <= float(rate) <= 1.0
        assert (tmp_path / "work" / "run" / "checkpoints" / "last.ckpt").is_file()
