"""benchmarks/oracle_offset.py: the oracle's grasps widened by an offset (the model's width_offset, on a
perfect learner). Offset 0 must be the clear CLI's oracle attempt for attempt; an offset widens the first
grasp of a round by exactly that much and moves nothing else of it."""

import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT, benchmark


@pytest.fixture(scope="module")
def runs():
    from vmfcontact.clear import compose_config, run

    mod = benchmark("oracle_offset")
    clear = run(compose_config(["policy=oracle", "objects=blobs", "rounds=1", "progress=false", "out=null"]))
    assert clear["attempts"] >= 2  # a round long enough to compare
    return clear, mod.run("blobs", "pile", 0.0, 1, 0), mod.run("blobs", "pile", 0.01, 1, 0)


def _attempts(res):
    return [a for r in res["round_records"] for a in r["attempts"]]


def test_offset_zero_is_the_clear_oracle_and_an_offset_widens_the_drawn_grasp(runs):
    clear, zero, wide = runs
    assert [(a["outcome"], a["object"]) for a in _attempts(zero)] == [
        (a["outcome"], a["object"]) for a in _attempts(clear)
    ]
    np.testing.assert_allclose([a["width"] for a in _attempts(zero)], [a["width"] for a in _attempts(clear)])
    first, ref = _attempts(wide)[0], _attempts(clear)[0]  # the same scene and draw: the same grasp, wider
    assert first["width"] == pytest.approx(min(ref["width"] + 0.01, 0.08))
    np.testing.assert_allclose(first["contact"], ref["contact"])
    assert wide["offset"] == 0.01 and zero["offset"] == 0.0


def test_a_stored_run_is_reused_only_when_current(runs, tmp_path):
    import json

    from vmfcontact.clear import stale_reason

    mod = benchmark("oracle_offset")
    _, _, wide = runs
    path = tmp_path / "oracle_blobs_pile_0.01.json"
    path.write_text(json.dumps(wide))
    assert stale_reason(wide, mod.overrides("blobs", "pile", 1, 0)) is None  # an oracle run to the check
    assert mod.stored(path, 0.01, mod.overrides("blobs", "pile", 1, 0))["attempts"] == wide["attempts"]
    assert mod.stored(path, 0.02, mod.overrides("blobs", "pile", 1, 0)) is None  # another offset
    assert mod.stored(path, 0.01, mod.overrides("blobs", "pile", 2, 0)) is None  # other rounds


def test_a_bad_offset_is_a_clear_error(tmp_path):
    r = subprocess.run(
        [sys.executable, "benchmarks/oracle_offset.py", "--offsets", "0,wide", "--out", str(tmp_path)],
        capture_output=True, text=True, cwd=ROOT,
    )  # fmt: skip
    assert r.returncode != 0 and "--offsets must be comma-separated numbers" in r.stderr
    r = subprocess.run(
        [sys.executable, "benchmarks/oracle_offset.py", "--offsets", "0.09", "--rounds", "1",
         "--out", str(tmp_path)],
        capture_output=True, text=True, cwd=ROOT,
    )  # fmt: skip
    assert r.returncode != 0 and "offset must be in [0, 0.08)" in r.stderr
    assert not list(tmp_path.glob("*.json"))  # nothing written for the refused run
