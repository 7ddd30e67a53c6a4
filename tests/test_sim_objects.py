"""Object sets and meshes: built-in sets load, bad meshes are rejected with the file named, and the
exact convex-piece ray casts agree with pybullet's own ray tests on the same geometry."""

from pathlib import Path

import numpy as np
import pybullet as p
import pytest
from omegaconf import OmegaConf

from vmfcontact import CONF_DIR
from vmfcontact.sim.mesh import MeshError, load_mesh, ray_cast, sample_surface, signed_distance, write_obj
from vmfcontact.sim.objects import load_object_set, resolve_path, spec_from_urdf

CONF = Path(CONF_DIR) / "objects"
SHARED = Path(__file__).resolve().parents[2] / "shared" / "objects"


def _set(name: str):
    return load_object_set(OmegaConf.to_container(OmegaConf.load(CONF / f"{name}.yaml"), resolve=True))


@pytest.mark.parametrize("name", ["everyday", "blobs"])
def test_builtin_sets_load_and_are_graspable_sizes(name):
    s = _set(name)
    assert len(s) == 12
    assert not s.rejected
    for spec, mesh in zip(s.objects, s.meshes):
        ext = mesh.extent
        assert 0.01 < ext.max() < 0.16, (spec.name, ext)
        assert ext.min() < 0.08, f"{spec.name} is too thick for the 8 cm hand: {ext}"


def test_nan_vertices_rejected_with_file_named():
    urdf = resolve_path("pybullet_data://random_urdfs/168/168.urdf")
    spec = spec_from_urdf(urdf)
    with pytest.raises(MeshError, match=r"168\.obj.*NaN"):
        load_mesh(spec.mesh, spec.scale)


def test_empty_and_absurd_meshes_rejected(tmp_path):
    empty = tmp_path / "empty.obj"
    empty.write_text("# nothing here\n")
    with pytest.raises(MeshError, match="empty.obj.*empty"):
        load_mesh(empty)
    flat = tmp_path / "flat.obj"
    flat.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 4 3\n")
    with pytest.raises(MeshError, match="flat.obj"):
        load_mesh(flat, 0.05)
    cube = resolve_path("pybullet_data://cube.obj")
    with pytest.raises(MeshError, match="cube.obj.*absurd size"):
        load_mesh(cube, 3.0)
    with pytest.raises(MeshError, match="cube.obj.*absurd size"):
        load_mesh(cube, 0.001)


def test_directory_set_skips_bad_files_and_names_them(tmp_path):
    good = resolve_path("pybullet_data://cube.obj").read_text()
    (tmp_path / "a.obj").write_text(good)
    (tmp_path / "b.obj").write_text(good.replace("v 1", "v nan", 1) if "v 1" in good else "v nan 0 0\n")
    s = load_object_set({"name": "tmp", "source": "dir", "path": str(tmp_path), "scale": 0.05})
    assert [o.name for o in s.objects] == ["a"]
    assert len(s.rejected) == 1
    assert "b.obj" in s.rejected[0]


def test_unknown_set_options_are_clear_errors():
    with pytest.raises(ValueError, match="unknown option.*colour"):
        load_object_set({"name": "x", "source": "items", "items": [], "colour": "red"})
    with pytest.raises(ValueError, match="unknown source"):
        load_object_set({"name": "x", "source": "ycb"})


def test_ray_cast_matches_pybullet_and_samples_lie_on_surface():
    mesh = load_mesh(resolve_path("pybullet_data://duck_vhacd.obj"), 0.04)
    rng = np.random.default_rng(0)
    pts, nrm = sample_surface(mesh, 2000, rng)
    assert len(pts) > 1500  # few samples fall inside overlapping pieces
    assert np.abs(signed_distance(mesh, pts)).max() < 1e-6
    assert np.allclose(np.linalg.norm(nrm, axis=1), 1)

    cid = p.connect(p.DIRECT)
    try:
        fname = write_obj(mesh)
        col = p.createCollisionShape(p.GEOM_MESH, fileName=fname, physicsClientId=cid)
        p.createMultiBody(0, col, physicsClientId=cid)
        d = rng.normal(size=(200, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        centre = mesh.vertices.mean(0)
        o = centre - 0.2 * d + rng.uniform(-0.01, 0.01, (200, 3))
        mine = ray_cast(mesh, o, d)
        theirs = p.rayTestBatch(o.tolist(), (o + 0.4 * d).tolist(), physicsClientId=cid)
    finally:
        p.disconnect(cid)
    hit_pb = np.array([r[0] >= 0 for r in theirs])
    both = hit_pb & mine["hit"]
    assert both.mean() > 0.8, (
        both.mean(),
        (hit_pb == mine["hit"]).mean(),
    )
    assert (hit_pb == mine["hit"]).mean() > 0.97, (
        both.mean(),
        (hit_pb == mine["hit"]).mean(),
    )
    entry_pb = np.array([r[3] for r in theirs])[both]
    entry = (o + mine["t_in"][:, None] * d)[both]
    err = np.linalg.norm(entry - entry_pb, axis=1)
    # pybullet pads convex hulls with a collision margin (~1 mm here), rounding edges: its hits sit
    # slightly outside the exact hull, more at grazing incidence near edges.
    outside = np.einsum("ij,ij->i", entry_pb - entry, -d[both])
    assert np.median(outside) > 0
    assert np.median(err) < 2e-3, np.quantile(err, [0.5, 0.9, 1])
    assert np.quantile(err, 0.9) < 4e-3, np.quantile(err, [0.5, 0.9, 1])


@pytest.mark.skipif(not (SHARED / "pile" / "test").is_dir(), reason="optional user mesh directory absent")
def test_user_directory_set_loads_when_present():
    s = load_object_set({"name": "pile_test", "source": "dir", "path": str(SHARED / "pile" / "test")})
    assert len(s) >= 30


def _labelled_fraction(directory) -> float:
    """Of the objects seen in the scenes' clouds, the fraction with at least one grasp label."""
    seen = labelled = 0
    for f in sorted(Path(directory).glob("*.npz")):
        z = np.load(f)
        ids = set(np.unique(z["point_object_ids"]).tolist()) - {-1}
        seen += len(ids)
        labelled += len(ids & set(np.unique(z["grasp_object_ids"]).tolist()))
    return labelled / seen


@pytest.mark.skipif(not (SHARED / "egad").is_dir(), reason="optional user mesh directory absent")
def test_egad_at_its_configured_scale_is_graspable_by_the_default_hand(tmp_path):
    """A label statistic on real generated piles: most EGAD objects get grasp labels from the Franka hand.
    At the former scale (0.0008, 8 cm) this was 13% on 12 scenes; at 0.0006, 87%."""
    from vmfcontact.data.datamodule import ensure_dataset

    cfg = OmegaConf.to_container(OmegaConf.load(CONF / "egad.yaml"), resolve=False)
    cfg["path"] = str(SHARED / "egad")
    d = ensure_dataset(tmp_path / "egad", 4, cfg, seed=7, sim="small")
    assert _labelled_fraction(d) >= 0.6
