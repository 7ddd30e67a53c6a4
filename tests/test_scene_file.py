"""The scene file and the generate CLI: round trip, atomic writes, corrupt files named, determinism per
(seed, index) whatever the workers, and an interrupted run that resumes to a complete, valid dataset."""

import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from vmfcontact import CONF_DIR
from vmfcontact.data import SceneData, SceneFileError, load_scene, save_scene, scene_filename
from vmfcontact.sim.objects import load_object_set
from vmfcontact.sim.pipeline import GenConfig, generate_scene

ROOT = Path(__file__).resolve().parents[1]
SMALL = [
    "sim.camera.width=160",
    "sim.camera.height=120",
    "sim.camera.fx=135",
    "sim.camera.fy=135",
    "sim.camera.renderer=tiny",
    "sim.scene.min_objects=2",
    "sim.scene.max_objects=3",
    "sim.labels.pairs_per_object=4",
    "sim.labels.gt_points=4000",
    "progress=false",
]


def _small_cfg() -> GenConfig:
    cfg = GenConfig.from_dict(OmegaConf.to_container(OmegaConf.load(Path(CONF_DIR) / "sim" / "default.yaml")))
    cfg.camera.width, cfg.camera.height, cfg.camera.fx, cfg.camera.fy = 160, 120, 135.0, 135.0
    cfg.camera.renderer = "tiny"
    cfg.scene.min_objects, cfg.scene.max_objects = 2, 3
    cfg.labels.pairs_per_object, cfg.labels.gt_points = 4, 4000
    return cfg


@pytest.fixture(scope="module")
def objects():
    return load_object_set(
        OmegaConf.to_container(OmegaConf.load(Path(CONF_DIR) / "objects" / "everyday.yaml"))
    )


@pytest.fixture(scope="module")
def scene(objects) -> SceneData:
    return generate_scene(objects, _small_cfg(), seed=7, index=3)[0]


def test_round_trip_is_exact_float32_world_frame(tmp_path, scene):
    path = save_scene(tmp_path / "s.npz", scene)
    assert [f.name for f in tmp_path.iterdir()] == ["s.npz"]  # no temporary file left
    back = load_scene(path)
    for k, v in scene.arrays().items():
        assert np.array_equal(getattr(back, k), v), k
        assert getattr(back, k).dtype == (np.int32 if k.endswith("ids") else np.float32), k
    assert back.meta["seed"] == 7
    assert back.meta["scene_index"] == 3
    assert back.meta["format_version"] == 1
    assert back.meta["object_set"] == "everyday"
    assert len(back.meta["object_names"]) == len(back.object_poses)
    assert back.meta["generator_version"]
    assert back.meta["object_scales"]


def test_data_package_import_is_light():
    code = (
        "import sys, vmfcontact.data; assert 'torch' not in sys.modules; assert 'pybullet' not in sys.modules"
    )
    subprocess.run(
        [sys.executable, "-c", code], check=True, env={**os.environ, "PYTHONPATH": str(ROOT / "src")}
    )


def test_truncated_and_corrupt_files_are_named(tmp_path, scene):
    path = save_scene(tmp_path / "s.npz", scene)
    raw = path.read_bytes()
    trunc = tmp_path / "truncated.npz"
    trunc.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(SceneFileError, match="truncated.npz.*truncated or corrupt"):
        load_scene(trunc)
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"not a zip file at all")
    with pytest.raises(SceneFileError, match="garbage.npz"):
        load_scene(garbage)
    with pytest.raises(SceneFileError, match="missing.npz"):
        load_scene(tmp_path / "missing.npz")


def test_validation_catches_inconsistent_arrays(tmp_path, scene):
    bad = replace(scene, grasp_baselines=scene.grasp_baselines * 2)
    with pytest.raises(SceneFileError, match="x.npz: grasp_baselines are not unit"):
        save_scene(tmp_path / "x.npz", bad)
    bad = replace(scene, grasp_widths=scene.grasp_widths + 0.1)
    with pytest.raises(SceneFileError, match="grasp_widths outside"):
        save_scene(tmp_path / "x.npz", bad)
    bad = replace(scene, normals=scene.normals[:-1])
    with pytest.raises(SceneFileError, match="normals has .* rows"):
        save_scene(tmp_path / "x.npz", bad)
    pts = scene.points.copy()
    pts[0, 0] = np.nan
    with pytest.raises(SceneFileError, match="points has NaN"):
        save_scene(tmp_path / "x.npz", replace(scene, points=pts))
    assert not list(tmp_path.iterdir())


def test_same_seed_and_index_give_identical_arrays(objects, scene):
    again = generate_scene(objects, _small_cfg(), seed=7, index=3)[0]
    for k, v in scene.arrays().items():
        assert np.array_equal(getattr(again, k), v), k
    other = generate_scene(objects, _small_cfg(), seed=7, index=4)[0]
    assert not np.array_equal(other.camera_pose, scene.camera_pose)


def _cli(*args: str, **kw) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    return subprocess.Popen(
        [sys.executable, "-m", "vmfcontact.generate", *args],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        **kw,
    )


def test_cli_interrupt_resume_and_validate(tmp_path):
    out = tmp_path / "ds"
    n = 6
    args = [f"out_dir={out}", f"num_scenes={n}", "seed=11", *SMALL]
    proc = _cli(*args, "workers=2", start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline and len(list(out.glob("scene_*.npz"))) < 2 and proc.poll() is None:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # interrupt mid-run, workers included
    proc.wait()
    done = sorted(out.glob("scene_*.npz"))
    assert 1 <= len(done) < n, "the run was not interrupted midway"
    victim = done[0]
    victim.write_bytes(victim.read_bytes()[:1000])  # and one file truncated

    res = _cli(*args, "workers=2")
    log = res.communicate(timeout=300)[0]
    assert res.returncode == 0, log
    assert f"{victim}" in log
    assert "corrupt" in log
    assert "done:" in log
    assert "already valid" in log
    files = sorted(out.glob("scene_*.npz"))
    assert [f.name for f in files] == [scene_filename(i) for i in range(n)]
    for f in files:
        load_scene(f)
    assert not list(out.glob(".*tmp*"))

    val = _cli(f"validate={out}")
    vlog = val.communicate(timeout=120)[0]
    assert val.returncode == 0, vlog
    assert f"{n} valid, 0 invalid, 0 missing" in vlog, vlog

    # the same scenes from one worker, in another order of work, are identical arrays
    ref = tmp_path / "ref"
    one = _cli(f"out_dir={ref}", "num_scenes=2", "start_index=4", "seed=11", *SMALL, "workers=1")
    assert one.communicate(timeout=300)[0]
    assert one.returncode == 0
    for i in (4, 5):
        a, b = load_scene(out / scene_filename(i)), load_scene(ref / scene_filename(i))
        for k, v in a.arrays().items():
            assert np.array_equal(getattr(b, k), v), (i, k)

    (out / scene_filename(2)).write_bytes(b"junk")
    bad = _cli(f"validate={out}")
    blog = bad.communicate(timeout=120)[0]
    assert bad.returncode == 1
    assert scene_filename(2) in blog


def test_cli_rejects_unknown_options(tmp_path):
    for opt, msg in (
        ("colour=red", "Could not override 'colour'"),
        ("sim.scene.colour=red", "colour"),
        ("objects=nonexistent", "Could not find 'objects/nonexistent'"),
    ):
        r = _cli(f"out_dir={tmp_path}", "num_scenes=1", opt)
        log = r.communicate(timeout=120)[0]
        assert r.returncode != 0, log
        assert msg in log, log
