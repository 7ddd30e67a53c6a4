"""Grasp inference: GraspPredictor on a trained smoke checkpoint, Grasps ranking/selection, cloud I/O, the
CLI."""

import subprocess
import sys

import numpy as np
import pytest
import torch
from test_train import ROOT

from vmfcontact.data.scene import load_scene
from vmfcontact.geometry.normals import estimate_normals
from vmfcontact.grasp import Grasps, match_to_ground_truth, pose_to_contact_grasp
from vmfcontact.gripper import FRANKA
from vmfcontact.predict import WIDTH_OFFSET, GraspPredictor, load_cloud, main
from vmfcontact.viz import gripper_outline, view_box


@pytest.fixture(scope="module")
def predictor(smoke_ckpt):
    return GraspPredictor.from_checkpoint(smoke_ckpt)


@pytest.fixture(scope="module")
def scene(smoke_data):
    files = sorted(smoke_data["id"].glob("scene_*.npz"))
    return max((load_scene(f) for f in files), key=lambda s: len(s.grasp_widths))


def test_grasps_are_consistent_poses_on_input_points(predictor, scene):
    g = predictor.predict(scene.points, scene.normals)
    n_contacts = predictor.config["encoder"]["num_contacts"]
    assert len(g) == n_contacts
    assert g.poses.shape == (n_contacts, 4, 4)
    R = g.poses[:, :3, :3]
    np.testing.assert_allclose(
        R.transpose(0, 2, 1) @ R, np.broadcast_to(np.eye(3), R.shape), atol=1e-5
    )  # float32
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-5)
    c, b, a = (
        x.numpy() for x in pose_to_contact_grasp(torch.from_numpy(g.poses), torch.from_numpy(g.widths))
    )
    np.testing.assert_allclose(c, g.contacts, atol=1e-6)
    np.testing.assert_allclose(b, g.baselines, atol=1e-6)
    np.testing.assert_allclose(
        np.einsum("ij,ij->i", a, b), 0.0, atol=1e-5
    )  # approach perpendicular to baseline (float32)
    # no offset head in this config: every contact is an input point (in the world frame, centre added back)
    np.testing.assert_allclose(g.contacts, scene.points[g.point_index], atol=1e-6)
    assert ((g.scores >= 0) & (g.scores <= 1)).all()
    assert (g.kappa > 0).all()
    assert ((g.widths >= 0) & (g.widths <= 0.08 + 1e-6)).all()
    assert np.isfinite(g.log_evidence).all()
    assert (g.posterior_kappa > 0).all()


def test_a_width_offset_widens_every_grasp_and_centres_the_hand_half_of_it_beyond_the_contact(
    predictor, smoke_ckpt, scene
):
    assert predictor.width_offset == WIDTH_OFFSET == 0.01  # the default: 1 cm wider than predicted
    as_predicted = GraspPredictor.from_checkpoint(smoke_ckpt, width_offset=0.0)
    a = as_predicted.predict(scene.points, scene.normals, seed=3)
    b = predictor.predict(scene.points, scene.normals, seed=3)
    np.testing.assert_allclose(b.widths, np.minimum(a.widths + 0.01, FRANKA.max_width), atol=1e-6)
    np.testing.assert_allclose(b.contacts, a.contacts, atol=1e-6)  # the same contacts, the same directions
    np.testing.assert_allclose(b.poses[:, :3, :3], a.poses[:, :3, :3], atol=1e-6)
    shift = b.poses[:, :3, 3] - a.poses[:, :3, 3]  # the hand's origin: half the added width along b
    np.testing.assert_allclose(shift, (b.widths - a.widths)[:, None] / 2 * a.baselines, atol=1e-6)
    for bad in (-0.001, float("nan"), FRANKA.max_width):
        with pytest.raises(ValueError, match="width_offset"):
            GraspPredictor.from_checkpoint(smoke_ckpt, width_offset=bad)


def test_same_cloud_same_grasps_and_translation_equivariance(predictor, scene):
    a = predictor.predict(scene.points, scene.normals, seed=3)
    b = predictor.predict(scene.points, scene.normals, seed=3)
    for name in ("contacts", "scores", "kappa", "log_evidence", "posterior_kappa", "poses"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    shift = np.array([0.7, -1.3, 0.25])
    c = predictor.predict(scene.points + shift, scene.normals, seed=3)  # the model sees the centred cloud
    np.testing.assert_allclose(c.contacts, a.contacts + shift, atol=1e-5)
    np.testing.assert_allclose(c.scores, a.scores, atol=1e-5)
    np.testing.assert_allclose(c.poses[:, :3, 3], a.poses[:, :3, 3] + shift, atol=1e-5)


def test_camera_frame_input_with_its_pose_gives_world_grasps(predictor, scene):
    T = scene.camera_pose.astype(np.float64)
    cam_pts = (scene.points - T[:3, 3]) @ T[:3, :3]  # world -> camera
    cam_nrm = scene.normals @ T[:3, :3]
    world = predictor.predict(scene.points, scene.normals)
    cam = predictor.predict(cam_pts, cam_nrm, camera_pose=T)
    np.testing.assert_allclose(cam.contacts, world.contacts, atol=1e-4)
    np.testing.assert_allclose(cam.scores, world.scores, atol=1e-4)


def test_any_size_is_resampled_and_normals_are_estimated_towards_the_viewpoint(predictor, scene):
    eye = scene.camera_pose[:3, 3]
    for n in (300, 2 * predictor.num_points):
        pts = scene.points[
            np.random.default_rng(0).choice(len(scene.points), n, replace=n > len(scene.points))
        ]
        g = predictor.predict(pts, viewpoint=eye)
        assert len(g) == predictor.config["encoder"]["num_contacts"]
        assert g.point_index.max() < n
        given = predictor.predict(pts, estimate_normals(pts, eye, 30))
        np.testing.assert_array_equal(g.scores, given.scores)


def test_estimated_normals_match_a_sphere_and_face_the_viewpoint():
    rng = np.random.default_rng(0)
    d = rng.normal(size=(3000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    pts = 0.05 * d
    n = estimate_normals(pts, np.array([0.0, 0.0, 1.0]), 20)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-9)
    cos = np.abs(np.einsum("ij,ij->i", n, d))
    assert np.quantile(cos, 0.05) > 0.99  # along the radius
    assert (np.einsum("ij,ij->i", n, np.array([0.0, 0, 1.0]) - pts) >= 0).all()  # towards the eye


def _toy(scores, certainty=None):
    g = len(scores)
    rng = np.random.default_rng(1)
    b = rng.normal(size=(g, 3))
    a = np.cross(b, rng.normal(size=(g, 3)))
    out = Grasps.from_arrays(rng.normal(size=(g, 3)), b, a, np.full(g, 0.04), np.asarray(scores, float))
    if certainty is not None:
        out.posterior_kappa = np.asarray(certainty, float)
    return out


def test_the_earlier_ranking_name_uncertainty_warns_and_ranks_by_certainty():
    g = _toy([0.2, 0.9, 0.5, 0.9, 0.1], certainty=[5.0, 1.0, 9.0, 3.0, 7.0])
    with pytest.warns(FutureWarning, match="now called 'certainty'"):
        old = g.order("uncertainty")
    np.testing.assert_array_equal(old, g.order("certainty"))
    np.testing.assert_array_equal(old, [2, 4, 0, 3, 1])  # the most certain first


def test_ranking_threshold_and_select():
    g = _toy([0.2, 0.9, 0.5, 0.9, 0.1], certainty=[5.0, 1.0, 9.0, 3.0, 7.0])
    np.testing.assert_array_equal(g.order("score"), [1, 3, 2, 0, 4])  # ties keep input order
    np.testing.assert_array_equal(g.order("certainty"), [2, 4, 0, 3, 1])
    np.testing.assert_array_equal(g.ranked("certainty").posterior_kappa, [9, 7, 5, 3, 1])
    # without a likelihood kappa the certainty is the posterior's alone: 1 / (1 - A3(k')), A3 = coth - 1/k
    k = np.array([5.0, 1.0, 9.0, 3.0, 7.0])
    np.testing.assert_allclose(g.certainty, 1 / (1 - (1 / np.tanh(k) - 1 / k)), rtol=1e-12)
    assert len(g.threshold(min_score=0.5)) == 3
    assert len(g.threshold(min_certainty=5.0)) == 3
    assert len(g.threshold(min_score=0.5, min_certainty=2.0)) == 2
    with pytest.raises(ValueError, match="unknown ranking"):
        g.order("entropy")
    # select: uniform among the k best, reproducible, k=1 is the best, empty stays empty
    rng = np.random.default_rng(0)
    picks = [int(np.flatnonzero(g.scores == g.select(3, "score", rng).scores[0])[0]) for _ in range(300)]
    counts = np.bincount(picks, minlength=5)
    assert set(np.flatnonzero(counts)) == {1, 2}  # scores 0.9 (two of them, index 1 first) and 0.5
    sel = [g.select(3, "certainty", rng).posterior_kappa[0] for _ in range(300)]
    assert set(sel) == {9.0, 7.0, 5.0}
    assert min(np.unique(sel, return_counts=True)[1]) > 60
    assert g.select(1, "certainty", 5).posterior_kappa[0] == 9.0
    np.testing.assert_array_equal(g.select(3, "score", 7).contacts, g.select(3, "score", 7).contacts)
    assert len(g[np.zeros(0, int)].select(10)) == 0
    with pytest.raises(ValueError, match="k must be"):
        g.select(0)


def test_most_certain_keeps_the_fraction_a_sort_would_keep():
    rng = np.random.default_rng(3)
    for trial in range(200):
        g = int(rng.integers(1, 30))
        fraction = float(rng.choice([0.1, 0.25, 0.5, 0.75, 1.0, rng.uniform(0.01, 1.0)]))
        cert = rng.integers(1, 12, size=g).astype(float) if trial % 2 else rng.uniform(1, 50, size=g)
        grasps = _toy(rng.uniform(size=g), certainty=cert)
        # brute force: the ceil(fraction g) most certain by a full sort, and every grasp tied with the last
        order = sorted(range(g), key=lambda i: -grasps.certainty[i])
        last = grasps.certainty[order[int(np.ceil(fraction * g)) - 1]]
        expect = {i for i in range(g) if grasps.certainty[i] >= last}
        assert set(np.flatnonzero(grasps.is_most_certain(fraction))) == expect
        if fraction == 0.5:  # the half: at least the median
            assert set(np.flatnonzero(grasps.certainty >= np.median(grasps.certainty))) == expect
        kept = grasps.most_certain(fraction)
        np.testing.assert_array_equal(kept.scores, grasps.scores[sorted(expect)])  # the input's order
    assert len(_toy([], certainty=[]).most_certain(0.5)) == 0
    for bad in (0.0, 1.5, -0.1, float("nan"), True):
        with pytest.raises(ValueError, match="fraction"):
            _toy([0.5], certainty=[1.0]).is_most_certain(bad)
    with pytest.raises(ValueError, match="a model with a flow"):
        _toy([0.5, 0.4]).is_most_certain(0.5)  # no certainty: NaN


def test_total_certainty_combines_likelihood_and_posterior():
    g = _toy([0.5, 0.5, 0.5], certainty=[1e6, 50.0, 50.0])
    g.kappa = np.array([50.0, 1e6, 50.0])
    a3 = lambda x: 1 / np.tanh(x) - 1 / x  # noqa: E731
    np.testing.assert_allclose(g.total_uncertainty, 1 - a3(g.kappa) * a3(g.posterior_kappa), rtol=1e-9)
    # either concentration alone bounds it; both at 50 ~ 25 (variances add, like resistors in parallel)
    np.testing.assert_allclose(g.certainty[:2], 50.0, rtol=1e-3)
    assert 24.0 < g.certainty[2] < 26.0
    g.kappa[:] = np.nan
    g.posterior_kappa[0] = np.nan
    assert np.isnan(g.total_uncertainty[0])
    assert np.isfinite(g.total_uncertainty[1:]).all()


def test_save_load_round_trip(tmp_path):
    g = _toy([0.3, 0.6], certainty=[1.0, 2.0])
    back = Grasps.load(g.save(tmp_path / "g.npz"))
    for name in g.__dataclass_fields__:
        np.testing.assert_array_equal(getattr(back, name), getattr(g, name))
    np.savez(tmp_path / "other.npz", points=np.zeros((3, 3)))
    with pytest.raises(ValueError, match="not a grasps file"):
        Grasps.load(tmp_path / "other.npz")


def test_label_rows_stack_into_the_same_grasps():
    """The label sampler's rows (Grasps.stack) keep their arrays and get the poses from_arrays builds."""
    rng = np.random.default_rng(2)
    c, b, a, w, sc = (
        rng.normal(size=(5, 3)),
        rng.normal(size=(5, 3)),
        rng.normal(size=(5, 3)),
        np.full(5, 0.04),
        rng.random(5),
    )
    g = Grasps.from_arrays(c, b, a, w, sc)
    s = Grasps.stack([(c[i], b[i], a[i], w[i], sc[i], i % 2) for i in range(5)])
    np.testing.assert_array_equal(s.poses, g.poses)
    np.testing.assert_array_equal(s.baselines, b)
    np.testing.assert_array_equal(s.scores, g.scores)
    np.testing.assert_array_equal(s.object_ids, [0, 1, 0, 1, 0])
    np.testing.assert_array_equal(g.object_ids, -1)
    assert len(Grasps.stack([])) == 0


def test_grasps_files_without_object_ids_load(tmp_path):
    g = _toy([0.3, 0.6])
    old = {name: getattr(g, name) for name in g.__dataclass_fields__ if name != "object_ids"}
    np.savez(tmp_path / "old.npz", **old)
    back = Grasps.load(tmp_path / "old.npz")
    np.testing.assert_array_equal(back.object_ids, [-1, -1])


def test_match_to_ground_truth_against_brute_force():
    g = _toy(np.linspace(0, 1, 20))
    rng = np.random.default_rng(2)
    gt_c, gt_b = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    m = match_to_ground_truth(g, gt_c, gt_b, radius=1.0)
    d = np.linalg.norm(g.contacts[:, None] - gt_c[None], axis=-1)
    np.testing.assert_allclose(m["distance"], d.min(1))
    j = d.argmin(1)
    cos = np.einsum("ij,ij->i", g.baselines, gt_b[j] / np.linalg.norm(gt_b[j], axis=1, keepdims=True))
    np.testing.assert_allclose(m["angle_deg"], np.degrees(np.arccos(np.clip(cos, -1, 1))), atol=1e-9)
    assert m["within_radius"] == pytest.approx((d.min(1) < 1.0).mean())
    self_match = match_to_ground_truth(g, g.contacts, g.baselines)
    assert self_match["median_distance"] == 0
    assert self_match["median_angle_deg"] < 1e-5


def test_gripper_outline_puts_the_contacts_on_the_fingers():
    g = _toy([1.0])
    pts = gripper_outline(g.poses[0], float(g.widths[0]))
    tip_l, base_l = pts[3], pts[4]
    # the contact lies on the first finger segment, at FRANKA.depth between its base and its tip
    s = (0.1034 - FRANKA.finger_joint_z) / (FRANKA.finger_z[1] - FRANKA.finger_joint_z)
    np.testing.assert_allclose(base_l + s * (tip_l - base_l), g.contacts[0], atol=1e-9)


def test_view_box_zooms_on_the_contacts_within_the_cloud():
    """The drawn region: the contacts' box grown by the margin, clipped to the cloud; the cloud without
    contacts. A 1 m table with objects in a 10 cm patch is drawn as that patch plus the margin."""
    rng = np.random.default_rng(0)
    table = np.c_[rng.uniform(0, 1, (2000, 2)), np.zeros(2000)]
    contacts = np.array([[0.40, 0.40, 0.02], [0.50, 0.45, 0.08]])
    lo, hi = view_box(table, contacts, margin=0.05)
    np.testing.assert_allclose(lo, [0.35, 0.35, 0.0])  # z clipped to the cloud (the table)
    np.testing.assert_allclose(hi, [0.55, 0.50, 0.0])
    lo, hi = view_box(np.r_[table, contacts], contacts, margin=0.05)
    np.testing.assert_allclose(hi, [0.55, 0.50, 0.08])  # the cloud reaches the top contact
    for empty in (None, np.zeros((0, 3))):
        lo, hi = view_box(table, empty)
        np.testing.assert_allclose(lo, table.min(0))
        np.testing.assert_allclose(hi, table.max(0))


def test_cloud_files_round_trip(tmp_path, scene):
    import open3d as o3d

    pts, nrm = scene.points[:500].astype(np.float64), scene.normals[:500].astype(np.float64)
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    pc.normals = o3d.utility.Vector3dVector(nrm)
    for ext in (".ply", ".pcd"):
        o3d.io.write_point_cloud(str(tmp_path / f"c{ext}"), pc)
        p, n, s = load_cloud(tmp_path / f"c{ext}")
        np.testing.assert_allclose(p, pts, atol=1e-6)
        np.testing.assert_allclose(n, nrm, atol=1e-6)
        assert s is None
    np.save(tmp_path / "c.npy", np.hstack([pts, nrm]))
    p, n, _ = load_cloud(tmp_path / "c.npy")
    np.testing.assert_array_equal(p, pts)
    np.testing.assert_array_equal(n, nrm)
    np.save(tmp_path / "xyz.npy", pts)
    assert load_cloud(tmp_path / "xyz.npy")[1] is None
    np.savez(tmp_path / "c.npz", points=pts)
    np.testing.assert_array_equal(load_cloud(tmp_path / "c.npz")[0], pts)


def test_bad_inputs_give_clear_errors(predictor, tmp_path, smoke_ckpt):
    pts = np.random.default_rng(0).normal(size=(1000, 3)) * 0.05
    bad = pts.copy()
    bad[17, 1] = np.nan
    with pytest.raises(ValueError, match=r"non-finite .*row 17"):
        predictor.predict(bad)
    with pytest.raises(ValueError, match="at least 64"):
        predictor.predict(pts[:10])
    with pytest.raises(ValueError, match=r"\(N, 3\) array, got shape \(1000, 2\)"):
        predictor.predict(pts[:, :2])
    with pytest.raises(ValueError, match="differ in shape"):
        predictor.predict(pts, pts[:999])
    with pytest.raises(ValueError, match="zero-length"):
        predictor.predict(pts, np.zeros_like(pts))
    with pytest.raises(ValueError, match="camera_pose"):
        predictor.predict(pts, camera_pose=np.eye(3))
    (tmp_path / "c.xyz").write_text("0 0 0\n")
    with pytest.raises(ValueError, match="unknown point-cloud extension '.xyz'"):
        load_cloud(tmp_path / "c.xyz")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_cloud(tmp_path / "missing.ply")
    (tmp_path / "empty.ply").write_text(
        "ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\nproperty float "
        "z\nend_header\n"
    )
    with pytest.raises(ValueError, match="no points"):
        load_cloud(tmp_path / "empty.ply")
    (tmp_path / "bad.npz").write_bytes(b"PK\x03\x04 not a zip")
    with pytest.raises(ValueError, match="cannot read"):
        load_cloud(tmp_path / "bad.npz")
    np.save(tmp_path / "wide.npy", np.zeros((5, 4)))
    with pytest.raises(ValueError, match=r"\(N, 3\) or \(N, 6\)"):
        load_cloud(tmp_path / "wide.npy")
    # a checkpoint whose stored config disagrees with its weights (another config's model)
    ckpt = torch.load(smoke_ckpt, map_location="cpu", weights_only=False)
    ckpt["vmfcontact_config"]["model"]["heads"]["hidden_dim"] = 48
    torch.save(ckpt, tmp_path / "other.ckpt")
    with pytest.raises(ValueError, match="weights do not match its config"):
        GraspPredictor.from_checkpoint(tmp_path / "other.ckpt")
    torch.save({"state_dict": {}}, tmp_path / "foreign.ckpt")
    with pytest.raises(ValueError, match="not written by vmfcontact.train"):
        GraspPredictor.from_checkpoint(tmp_path / "foreign.ckpt")
    # the CLI turns them into one-line errors
    np.save(tmp_path / "nan.npy", bad)
    for argv, msg in (
        ([f"ckpt={smoke_ckpt}", f"input={tmp_path / 'nan.npy'}"], "non-finite"),
        ([f"ckpt={smoke_ckpt}", f"input={tmp_path / 'c.xyz'}"], "unknown point-cloud extension"),
        ([f"ckpt={tmp_path / 'other.ckpt'}", f"input={tmp_path / 'nan.npy'}"], "weights do not match"),
        ([f"ckpt={smoke_ckpt}", "input=x.ply", "colour=red"], "unknown argument 'colour=red'"),
        ([f"ckpt={smoke_ckpt}"], "missing argument input"),
        (
            [f"ckpt={smoke_ckpt}", f"input={tmp_path / 'nan.npy'}", "width_offset=-0.01"],
            "width_offset must be in",
        ),
        ([f"ckpt={smoke_ckpt}", f"input={tmp_path / 'nan.npy'}", "width_offset=wide"], "width_offset"),
        (
            [f"ckpt={smoke_ckpt}", f"input={tmp_path / 'nan.npy'}", "direction_evidence=stage"],
            "direction_evidence must be one of",
        ),
    ):
        with pytest.raises(SystemExit, match=msg):
            main(argv)


def test_cli_writes_ranked_grasps_and_a_picture_with_ground_truth(smoke_ckpt, smoke_data, tmp_path, scene):
    files = sorted(smoke_data["id"].glob("scene_*.npz"))
    src = next(f for f in files if len(load_scene(f).grasp_widths))
    out, png = tmp_path / "g.npz", tmp_path / "g.png"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "vmfcontact.predict",
            f"ckpt={smoke_ckpt}",
            f"input={src}",
            f"out={out}",
            f"render={png}",
            "top=12",
            "sort=certainty",
            "collision_check=false",
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert "nearest ground-truth grasp of the 12 shown" in r.stdout
    g = Grasps.load(out)
    assert (np.diff(g.certainty) <= 0).all()  # saved best first by the chosen ranking
    assert png.stat().st_size > 20_000
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # by default the collision check drops grasps (a 30-step model's mostly hit the table or the object)
    checked = subprocess.run(
        [sys.executable, "-m", "vmfcontact.predict", f"ckpt={smoke_ckpt}", f"input={src}", f"out={out}"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert checked.returncode == 0, checked.stderr[-2000:]
    assert len(Grasps.load(out)) < len(g) == 256
    bad = subprocess.run(
        [
            sys.executable,
            "-m",
            "vmfcontact.predict",
            f"ckpt={smoke_ckpt}",
            f"input={src}",
            "collision_check=maybe",
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert bad.returncode != 0
    assert "collision_check must be true or false" in bad.stderr


def test_collision_check_keeps_only_grasps_whose_swept_hand_is_free(predictor, scene):
    from vmfcontact.geometry.collision import swept_hand_collisions_reference

    every = predictor.predict(scene.points, scene.normals, seed=1, table_height=0.0)
    free = predictor.predict(scene.points, scene.normals, seed=1, table_height=0.0, collision_check=True)
    assert len(free) < len(every)  # the floor and neighbours rule some grasps out
    assert predictor.pregrasp_clearance == 0.02  # the hand checked opened to width + 2 cm, as the labels
    opening = np.minimum(free.widths + 0.02, 0.08)
    hit = swept_hand_collisions_reference(
        scene.points, free.poses, opening, clearance=predictor.clearance, margin=predictor.collision_margin
    )
    assert not hit.any()
    predictor.pregrasp_clearance = None  # the hand checked fully open instead
    try:
        wide = predictor.predict(scene.points, scene.normals, seed=1, table_height=0.0, collision_check=True)
    finally:
        predictor.pregrasp_clearance = 0.02
    hit = swept_hand_collisions_reference(
        scene.points, wide.poses, np.full(len(wide), 0.08), clearance=predictor.clearance,
        margin=predictor.collision_margin,
    )  # fmt: skip
    assert not hit.any()
    assert {tuple(p.ravel()) for p in wide.poses} != {tuple(p.ravel()) for p in free.poses}
    # kept grasps are the same contacts (scores, widths, baselines unchanged), each with one of its best bins
    pos = {int(i): k for k, i in enumerate(every.point_index)}
    k = np.array([pos[int(i)] for i in free.point_index])
    np.testing.assert_array_equal(free.scores, every.scores[k])
    np.testing.assert_array_equal(free.baselines, every.baselines[k])
    np.testing.assert_allclose(np.einsum("ij,ij->i", free.approaches, free.baselines), 0.0, atol=1e-6)
    # from above or the side, as every bin: the bins are built around the likelihood's direction and
    # each pose re-orthogonalises its bin to the posterior's: a side approach tilts by the angle between them
    assert (free.approaches[:, 2] <= np.sin(np.radians(5.0))).all()


def test_the_model_sees_only_points_above_the_table(predictor, scene):
    g = predictor.predict(scene.points, scene.normals, seed=2, table_height=0.0)
    assert predictor.min_height is not None
    assert (scene.points[g.point_index, 2] > predictor.min_height).all()
    fitted = predictor.predict(scene.points, scene.normals, seed=2)  # the table found by RANSAC instead
    assert (scene.points[fitted.point_index, 2] > predictor.min_height - 0.003).all()


def test_expected_success_discounts_the_score_by_the_direction_certainty():
    g = _toy([0.9, 0.6, 0.6], certainty=[1.0, 1e4, 50.0])
    c = 1 - np.cos(np.deg2rad(15.0))
    k = g.certainty
    want = g.scores * (1 - np.exp(-k * c)) / (1 - np.exp(-2 * k))
    np.testing.assert_allclose(g.expected_success, want, rtol=1e-12)
    # an uncertain high score loses to a certain lower one; without any concentration the score alone
    np.testing.assert_array_equal(g.order("expected"), [1, 2, 0])
    g.posterior_kappa[:] = np.nan
    np.testing.assert_array_equal(g.expected_success, g.scores)


def test_normals_at_some_points_match_open3d_for_all(scene):
    """The subset estimate (cKDTree + batched PCA) equals open3d's estimate for every point, at those
    points."""
    pts = scene.points.astype(np.float64)
    eye = scene.camera_pose[:3, 3]
    at = np.random.default_rng(0).choice(len(pts), 500, replace=False)
    full = estimate_normals(pts, eye, 30)
    some = estimate_normals(pts, eye, 30, at=at)
    assert some.shape == (500, 3)
    cos = np.einsum("ij,ij->i", some, full[at])
    assert np.quantile(cos, 0.99) > 1 - 1e-9
    assert (cos > 1 - 1e-6).mean() > 0.995
    assert (np.einsum("ij,ij->i", some, eye - pts[at]) >= 0).all()
