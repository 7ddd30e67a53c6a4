"""Crafted and broken inputs: checkpoints that would run code, truncated clouds, bad CLI arguments and
outputs."""

import copy
import os
import pickle
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import assert_one_line_error, cli

from vmfcontact.checkpoint import CheckpointError, check_model_config, load_checkpoint, read_checkpoint

ROOT = Path(__file__).resolve().parents[1]
COMMITTED = ROOT / "results" / "cpu_runs" / "cpu" / "checkpoints" / "last.ckpt"


# --------------------------------------------------------------------------------------------- checkpoints
class _Payload:
    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


def test_a_pickle_payload_in_a_checkpoint_is_refused_and_never_runs(tmp_path):
    marker = tmp_path / "pwned"
    bad = tmp_path / "bad.ckpt"
    torch.save({"state_dict": {}, "vmfcontact_config": {}, "x": _Payload(marker)}, bad)
    with open(tmp_path / "check.pkl", "wb") as f:  # the payload does run under a plain unpickler
        pickle.dump(_Payload(tmp_path / "control"), f)
    pickle.loads((tmp_path / "check.pkl").read_bytes())
    assert (tmp_path / "control").exists()
    with pytest.raises(CheckpointError, match="refused.*not plain data"):
        load_checkpoint(bad)
    assert not marker.exists()
    proc = cli("vmfcontact.evaluate", f"ckpt={bad}", f"data_dir={tmp_path}")
    assert_one_line_error(proc, str(bad), "refused")
    assert not marker.exists()


@pytest.fixture(scope="module")
def committed():
    return torch.load(COMMITTED, map_location="cpu", weights_only=True)


def test_the_committed_checkpoint_loads_weights_only():
    model, objective, cfg, step = load_checkpoint(COMMITTED)
    assert step > 0
    assert model.flow is not None
    assert objective.baseline == cfg["loss"]["baseline"]
    assert not model.training


def test_the_committed_stage_density_checkpoint_is_the_committed_model_plus_a_density():
    """``stage2q.ckpt`` (``vmfcontact.fit_density`` on the committed model): every weight of the committed
    model, unchanged, plus a stage-2 density with its certainty budget."""
    base = read_checkpoint(COMMITTED)["state_dict"]
    stage = read_checkpoint(COMMITTED.with_name("stage2q.ckpt"))["state_dict"]
    added = set(stage) - set(base)
    assert set(base) <= set(stage) and added
    assert all(k.startswith("model.stage_flow.") for k in added)
    assert all(torch.equal(base[k], stage[k]) for k in base)
    model, _, cfg, _ = load_checkpoint(COMMITTED.with_name("stage2q.ckpt"))
    assert model.stage_flow is not None and cfg["model"]["stage_flow"]["stage"] == 2
    assert cfg["model"]["stage_flow"]["evidence_offset"] < 0  # the budget lowers the evidence


@pytest.mark.parametrize(
    "key,value",
    [
        (("loss", "_target_"), "numpy.savetxt"),
        (("model", "heads", "_target_"), "os.system"),
        (("encoder", "_target_"), "torch.load"),
        (("flow", "_args_"), ["x"]),
        (("model", "prior_concentration"), "${oc.env:HOME}"),
    ],
)
def test_a_stored_config_naming_a_foreign_target_is_refused(committed, tmp_path, key, value):
    marker = tmp_path / "written.txt"
    node = cfg = copy.deepcopy(committed["vmfcontact_config"])
    for k in key[:-1]:
        node = node[k]
    node[key[-1]] = value
    if value == "numpy.savetxt":
        node.update(fname=str(marker), X=[1.0])
    bad = tmp_path / "crafted.ckpt"
    torch.save({**committed, "vmfcontact_config": cfg}, bad)
    with pytest.raises(CheckpointError, match="refused config key " + r"\.".join(key).replace("[", r"\[")):
        load_checkpoint(bad)
    assert not marker.exists()


def test_the_allow_list_accepts_every_shipped_config(committed, tmp_path):
    from omegaconf import OmegaConf

    from vmfcontact.train import compose_config

    check_model_config(committed["vmfcontact_config"], "committed")
    for enc in ("pointnet2", "pointnext", "spotr"):
        for flow in ("autoregressive", "coupling", "radial", "residual", "residual_truncated"):
            cfg = compose_config(
                [f"encoder={enc}", f"flow={flow}", "loss=bayes", "recon=true", "logger=none"], tmp_path
            )
            check_model_config(OmegaConf.to_container(cfg, resolve=True), f"{enc}/{flow}")
    with pytest.raises(CheckpointError, match="does not exist"):
        read_checkpoint("/nonexistent.ckpt")


# ----------------------------------------------------------------------------------------------- clouds
@pytest.mark.parametrize("ext,ascii_", [(".ply", False), (".ply", True), (".pcd", False), (".pcd", True)])
def test_a_truncated_cloud_file_names_the_file_and_the_counts(tmp_path, ext, ascii_):
    import open3d as o3d

    from vmfcontact.predict import load_cloud

    pc = o3d.geometry.PointCloud()
    pc.points = o3d.utility.Vector3dVector(np.random.default_rng(0).random((500, 3)))
    good = tmp_path / f"good{ext}"
    o3d.io.write_point_cloud(str(good), pc, write_ascii=ascii_)
    assert len(load_cloud(good)[0]) == 500
    raw = good.read_bytes()
    cut = tmp_path / f"cut{ext}"
    cut.write_bytes(raw[: len(raw) * 2 // 3])
    with pytest.raises(ValueError, match=rf"{cut}: truncated.*announces 500 points, the file holds \d+"):
        load_cloud(cut)


# ------------------------------------------------------------------------------------------ predict CLI
@pytest.fixture(scope="module")
def cloud(tmp_path_factory):
    p = tmp_path_factory.mktemp("cloud") / "cloud.npy"
    np.save(p, np.random.default_rng(0).normal(0, 0.05, (300, 3)) + [0, 0, 0.1])
    return p


@pytest.mark.parametrize(
    "args,needle",
    [
        (["out=grasps.txt"], "out="),
        (["out={file}/sub/grasps.npz"], "out="),
        (["render={file}/x.png"], "render="),
        (["device=cuda:7"], "device=cuda:7"),
        (["viewpoint=1,2"], "viewpoint"),
        (["top=abc"], "top"),
        (["camera_pose={nan}"], "NaN"),
    ],
)
def test_predict_checks_its_arguments_and_outputs_before_inference(cloud, tmp_path, args, needle):
    nan = tmp_path / "pose.npy"
    pose = np.eye(4)
    pose[0, 3] = np.nan
    np.save(nan, pose)
    args = [a.format(file=cloud, nan=nan) for a in args]
    proc = cli("vmfcontact.predict", f"ckpt={COMMITTED}", f"input={cloud}", *args, cwd=tmp_path)
    assert_one_line_error(proc, needle)
    assert "points ->" not in proc.stdout  # no inference ran
    assert not list(tmp_path.glob("*.npz"))
    assert not list(tmp_path.glob("*.png"))


# ----------------------------------------------------------------------------------------- generate CLI
def test_generate_turns_bad_options_and_outputs_into_one_line(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("")
    (tmp_path / "empty").mkdir()
    corrupt = tmp_path / "corrupt"
    corrupt.mkdir()
    (corrupt / "dataset.json").write_text("{not json")
    cases = [
        (["num_scenes=-1", f"out_dir={tmp_path / 'neg'}"], "num_scenes"),
        ([f"out_dir={afile}/sub", "num_scenes=1"], "out_dir="),
        ([f"out_dir={corrupt}", "num_scenes=1"], "dataset.json is corrupt"),
        (["sim.camera.width=0", f"out_dir={tmp_path / 'w0'}"], "sim.camera.width"),
        ([f"validate={tmp_path / 'missing'}"], "no such directory"),
        ([f"validate={tmp_path / 'empty'}"], "no scene files"),
        (["validate="], "validate="),
        (
            ["objects=dir", f"objects.path={tmp_path / 'empty'}", f"out_dir={tmp_path / 'o'}"],
            "no .urdf or .obj",
        ),
    ]
    for args, needle in cases:
        assert_one_line_error(cli("vmfcontact.generate", *args), needle)
    assert not (tmp_path / "neg" / "dataset.json").exists()
    assert not (tmp_path / "w0").exists()


def test_bad_urdf_numbers_reject_the_object_and_empty_views_are_invalid(tmp_path, smoke_data):
    from vmfcontact.data.scene import load_scene, save_scene
    from vmfcontact.generate import validate_dir
    from vmfcontact.sim.mesh import MeshError
    from vmfcontact.sim.objects import spec_from_urdf

    urdf = tmp_path / "o.urdf"
    urdf.write_text(
        '<robot name="o"><link name="l"><inertial><mass value="heavy"/></inertial>'
        '<collision><geometry><mesh filename="o.obj"/></geometry></collision></link></robot>'
    )
    with pytest.raises(MeshError, match=f"{urdf}: bad number"):
        spec_from_urdf(urdf)
    src = sorted(Path(smoke_data["id"]).glob("scene_*.npz"))[0]
    d = load_scene(src)
    d.points, d.normals, d.point_object_ids = d.points[:0], d.normals[:0], d.point_object_ids[:0]
    save_scene(tmp_path / "v" / "scene_000000_v00.npz", d)
    assert validate_dir(tmp_path / "v") == 1


def test_a_folder_of_scenes_made_another_way_is_refused_and_kept(tmp_path, smoke_data):
    """generate and the training data module resume a folder only with the objects and settings its scenes
    were made with; otherwise they stop naming the first difference, and every file stays as it was."""
    import json
    import shutil

    from omegaconf import OmegaConf

    from vmfcontact import CONF_DIR
    from vmfcontact.data.datamodule import ensure_dataset
    from vmfcontact.generate import GenerateError, run

    d = tmp_path / "everyday"
    shutil.copytree(smoke_data["id"], d)
    before = {f.name: f.read_bytes() for f in d.iterdir()}
    manifest = json.loads((d / "dataset.json").read_text())
    n = manifest["num_scenes"]
    base = {
        "objects": manifest["objects"], "out_dir": str(d), "num_scenes": n, "start_index": 0,
        "seed": manifest["seed"], "workers": 1, "validate": None, "compress": False, "progress": False,
        "sim": manifest["sim"], "gripper": manifest["gripper"],
    }  # fmt: skip
    margin = manifest["sim"]["labels"]["collision_margin"]
    sim = {**manifest["sim"], "labels": {**manifest["sim"]["labels"], "collision_margin": margin / 2}}
    blobs = OmegaConf.to_container(OmegaConf.load(Path(CONF_DIR, "objects", "blobs.yaml")), resolve=True)
    cases = [
        ({"sim": sim}, f"sim.labels.collision_margin={margin!r} \\(now {margin / 2!r}\\)"),
        ({"objects": blobs, "num_scenes": n + 1}, "objects.name='everyday' \\(now 'blobs'\\)"),
    ]
    for change, needle in cases:
        with pytest.raises(
            GenerateError, match=f"{d} holds scenes made with {needle}: choose another out_dir"
        ):
            run({**base, **change})
        args = {
            "sim": change.get("sim", manifest["sim"]),
            "objects": change.get("objects", manifest["objects"]),
        }
        with pytest.raises(ValueError, match=f"{needle}, unlike data.generate"):
            ensure_dataset(d, n, args["objects"], manifest["seed"], args["sim"])
        assert {f.name: f.read_bytes() for f in d.iterdir()} == before  # nothing written, nothing lost
    # the settings it was made with resume it: every scene is skipped, none is made again
    summary = run(base)
    assert (summary["generated"], summary["skipped_valid"]) == (0, n)
    assert {f.name: f.read_bytes() for f in d.glob("scene_*.npz")} == {
        k: v for k, v in before.items() if k.startswith("scene_")
    }
    # a dataset.json from before an option existed compares that option at its default
    old = json.loads((d / "dataset.json").read_text())
    del old["sim"]["labels"]["collision_margin"]
    (d / "dataset.json").write_text(json.dumps(old))
    assert ensure_dataset(d, n, manifest["objects"], manifest["seed"], manifest["sim"]) == d


# ------------------------------------------------------------------------------------------- table/clear
def test_table_and_clear_refuse_bad_outputs_in_one_line(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("")
    assert_one_line_error(
        cli("vmfcontact.table", f"runs_dir={ROOT / 'results' / 'cpu_runs'}", f"out={afile}"), "out="
    )
    assert_one_line_error(cli("vmfcontact.table", f"runs_dir={tmp_path / 'none'}"), "none")
    assert_one_line_error(cli("vmfcontact.clear", "policy=oracle", "rounds=1", f"out={afile}/x.json"), "out=")
    assert_one_line_error(cli("vmfcontact.clear", "policy=oracle", "rounds=0"), "rounds")


# ------------------------------------------------------------------------------------------------- small
def test_posterior_update_has_finite_gradients_at_denormal_totals():
    from vmfcontact.distributions.vmf import posterior_update

    mu0 = torch.tensor([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    mu = torch.tensor([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    k0 = torch.tensor([1e-40, 0.0], requires_grad=True)  # denormal in float32
    m = torch.tensor([1e-41, 0.0], requires_grad=True)
    mu_post, kappa_post = posterior_update(mu0, k0, mu, m, exact=False)
    (mu_post.sum() + kappa_post.sum()).backward()
    assert torch.isfinite(k0.grad).all()
    assert torch.isfinite(m.grad).all()
    assert torch.equal(mu_post, mu0)
    normal = posterior_update(mu0[:1], torch.tensor([2.0]), mu[:1], torch.tensor([2.0]), exact=False)[0]
    assert torch.allclose(normal, torch.tensor([[0.5, 0.0, 0.5]]))


def test_the_mesh_cache_is_per_user(tmp_path, monkeypatch):
    from vmfcontact.sim.mesh import load_mesh, mesh_cache_dir, write_obj

    monkeypatch.delenv("VMFCONTACT_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert mesh_cache_dir() == tmp_path / "xdg" / "vmfcontact" / "meshes"
    monkeypatch.setenv("VMFCONTACT_CACHE_DIR", str(tmp_path / "mine"))
    obj = tmp_path / "cube.obj"
    v = [(x, y, z) for x in (0, 1) for y in (0, 1) for z in (0, 1)]
    obj.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in v) + "f 1 2 3\nf 5 6 7\n")
    out = Path(write_obj(load_mesh(obj, 0.05)))
    assert out.parent == tmp_path / "mine" / "meshes"
    assert out.is_file()
    assert not os.stat(out.parent).st_mode & 0o022  # not writable by others
