"""benchmarks/selection.py --compare: two models' selection runs, paired pile by pile (brute-force oracle)."""

import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT, benchmark


def _selection():
    return benchmark("selection")


def _run(ckpt: str, piles: dict[int, list[str]], top_k: int = 3, seed: int = 0) -> dict:
    """A stored run: each pile's trial outcomes, every ranking taking the candidates in their given order."""
    recs = {}
    for i, outcomes in piles.items():
        cand = list(range(10, 10 + len(outcomes)))  # grasp indices, not positions
        order = cand[::-1] if i % 2 else cand
        rank = {name: order[:top_k] for name in _selection().RANKINGS}
        recs[str(i)] = {
            "index": i,
            "grasps": len(outcomes),
            "candidates": cand,
            "outcomes": outcomes,
            "rank": rank,
        }
    settings = {"ckpt": ckpt, "seed": seed, "pool": 50, "top_k": top_k, "sim": {"camera": 1}, "extra": []}
    return {"settings": settings, "piles": {"blobs": recs}}


def _row(text: str, rule: str) -> list[str]:
    return next(line for line in text.splitlines() if line.startswith(f"| {rule} |")).split("|")[2:-1]


def test_two_models_are_compared_pile_by_pile_on_the_piles_both_hold():
    h, d, c = "held", "dropped", "collision"
    a = _run("a.ckpt", {0: [h, d, h, h], 1: [d, d, h], 2: [h, h, h], 3: [h]})
    b = _run("b.ckpt", {0: [h, h, h, d], 1: [h, d, c], 2: [d, h, h]})  # pile 3 only in A: left out
    b["settings"]["extra"] = ["width_offset=0.01"]  # the model side may differ
    text = _selection().compare(a, b, top_k=2)

    def top(
        run: dict, i: int, k: int
    ) -> float:  # brute force: the mean outcome of the first k of the ranking
        r = run["piles"]["blobs"][str(i)]
        held = {g: o == "held" for g, o in zip(r["candidates"], r["outcomes"])}
        return float(np.mean([held[g] for g in r["rank"]["score"][:k]]))

    x = np.array([top(a, i, 2) for i in range(3)])
    y = np.array([top(b, i, 2) for i in range(3)])
    assert "3 piles in both" in text
    cells = _row(text, "score")
    assert cells[0].strip().startswith(f"{100 * x.mean():.1f} ")
    assert cells[1].strip().startswith(f"{100 * y.mean():.1f} ")
    assert cells[2].strip().startswith(f"{100 * (y - x).mean():+.1f} ")
    assert "top 2" in text.splitlines()[0]


def test_runs_of_other_piles_or_another_rule_are_refused():
    sel = _selection()
    a = _run("a.ckpt", {0: ["held"]})
    with pytest.raises(ValueError, match="seed"):
        sel.compare(a, _run("b.ckpt", {0: ["held"]}, seed=1))
    other_sim = _run("b.ckpt", {0: ["held"]})
    other_sim["settings"]["sim"] = {"camera": 2}
    with pytest.raises(ValueError, match="sim"):
        sel.compare(a, other_sim)
    with pytest.raises(ValueError, match=r"top_k must be in \[1, 3\]"):
        sel.compare(a, _run("b.ckpt", {0: ["held"]}), top_k=10)  # the runs kept each ranking's best 3 only


def test_the_cli_names_an_unreadable_run(tmp_path):
    good = tmp_path / "a.json"
    good.write_text(json.dumps(_run("a.ckpt", {0: ["held", "dropped"]})))
    bad = tmp_path / "b.json"
    bad.write_text("{ not json")
    cmd = [sys.executable, "benchmarks/selection.py", "--compare", str(good)]
    r = subprocess.run([*cmd, str(bad)], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode != 0 and "b.json" in r.stderr and "Traceback" not in r.stderr
    r = subprocess.run([*cmd, str(good), "--top-k", "2"], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0 and _row(r.stdout, "score")[2].strip().startswith("+0.0 ")
