"""Scenes and views: objects settle at rest inside the workspace, observed points lie on the ground-truth
surface within the noise, normals face the camera, and the projection honours the intrinsics."""

from pathlib import Path

import numpy as np
import pybullet as p
import pytest
from conftest import sim_config
from omegaconf import OmegaConf
from scipy.spatial.transform import Rotation

from vmfcontact import CONF_DIR
from vmfcontact.sim.camera import CameraConfig, back_project, dex_noise, intrinsics, load_egl, look_at, render
from vmfcontact.sim.mesh import signed_distance
from vmfcontact.sim.objects import load_object_set
from vmfcontact.sim.pipeline import GenConfig, generate_scene
from vmfcontact.sim.scene import SceneConfig, build_scene

CONF = Path(CONF_DIR) / "objects"


@pytest.fixture(scope="module")
def everyday():
    return load_object_set(OmegaConf.to_container(OmegaConf.load(CONF / "everyday.yaml")))


@pytest.mark.parametrize("layout", ["pile", "packed"])
def test_scene_settles_at_rest_inside_the_workspace(everyday, layout):
    scene = build_scene(
        everyday, SceneConfig(layout=layout, min_objects=4, max_objects=4), np.random.default_rng(2)
    )
    try:
        assert 1 <= len(scene.bodies) <= 4
        for k, b in enumerate(scene.bodies):
            lin, ang = p.getBaseVelocity(b, physicsClientId=scene.client)
            assert np.linalg.norm(lin) < 0.02
            assert np.linalg.norm(ang) < 0.5
            R, t = scene.pose(k)
            assert (0 <= t[:2]).all()
            assert (t[:2] <= 0.3).all()
            lowest = (scene.mesh(k).vertices @ R.T + t)[:, 2].min()
            assert lowest > -0.003, "object sunk into the floor"
            for o in scene.bodies[k + 1 :]:
                pts = p.getClosestPoints(b, o, 0.0, physicsClientId=scene.client)
                assert all(pt[8] > -0.005 for pt in pts), "objects interpenetrate"
        # resting means supported: stepping one more second moves nothing much
        before = scene.poses7()[:, :3]
        for _ in range(240):
            p.stepSimulation(physicsClientId=scene.client)
        assert np.abs(scene.poses7()[:, :3] - before).max() < 0.01
    finally:
        scene.close()


def _aabb_matches(scene, k):
    """The simulated body's AABB is that of object k's mesh (scene.mesh, at its scale) at its pose, grown by
    pybullet's constant collision margin: the world box around the mesh's own box turned to the pose."""
    R, t = scene.pose(k)
    m = scene.mesh(k).vertices
    box = np.stack([m.min(0), m.max(0)])  # (2, 3): the mesh's own box
    corners = np.array([[box[i, 0], box[j, 1], box[h, 2]] for i in (0, 1) for j in (0, 1) for h in (0, 1)])
    v = corners @ R.T + t
    lo, hi = p.getAABB(scene.bodies[k], physicsClientId=scene.client)
    below, above = v.min(0) - np.asarray(lo), np.asarray(hi) - v.max(0)  # the growth on each side, (3,)
    np.testing.assert_allclose(below, above, atol=1e-5)  # the same on both sides of each axis
    assert (below > 0).all() and (below < 0.0035).all(), below  # ~2-3 mm; an unscaled body: 4 mm more


@pytest.mark.parametrize("layout", ["pile", "packed"])
def test_a_scale_range_scales_each_body_and_its_mesh_alike(everyday, layout):
    cfg = SceneConfig(layout=layout, min_objects=3, max_objects=3, scale_range=[0.6, 0.8])
    assert cfg.scale_range == (0.6, 0.8)
    scene = build_scene(everyday, cfg, np.random.default_rng(2))
    try:
        assert scene.bodies
        for k in range(len(scene.bodies)):
            f = scene.scale(k)
            assert 0.6 <= f <= 0.8
            base = everyday.meshes[scene.object_index[k]]
            np.testing.assert_allclose(scene.mesh(k).extent, f * base.extent, rtol=1e-9)
            np.testing.assert_allclose(scene.mesh(k).area(), f**2 * base.area(), rtol=1e-9)
            _aabb_matches(scene, k)
    finally:
        scene.close()
    for bad in ([0.0, 1.0], [0.9, 0.8], [float("nan"), 1.0]):
        with pytest.raises(ValueError, match="scale_range"):
            SceneConfig(scale_range=bad)


def test_a_scaled_scene_file_records_and_restores_its_scales(everyday):
    from vmfcontact.sim.pipeline import restore_scene

    cfg = _cfg("none")
    cfg.scene.scale_range = (0.7, 0.9)
    d = generate_scene(everyday, cfg, seed=5, index=0)[0]
    factors = d.meta["object_scale_factors"]
    assert len(factors) == len(d.object_poses) > 0 and all(0.7 <= f <= 0.9 for f in factors)
    for spec_scale, i, f in zip(d.meta["object_scales"], d.meta["object_set_indices"], factors):
        np.testing.assert_allclose(spec_scale, np.asarray(everyday.objects[i].scale) * f)
    scene = restore_scene(d, everyday)
    try:
        assert [scene.scale(k) for k in range(len(scene.bodies))] == factors
        for k in range(len(scene.bodies)):
            _aabb_matches(scene, k)
    finally:
        scene.close()
    # the labels were sampled on the scaled meshes: every contact lies on its object's scaled surface
    for k in range(len(d.object_poses)):
        sel = d.grasp_object_ids == k
        pose = d.object_poses[k].astype(np.float64)
        local = (d.grasp_contacts[sel].astype(np.float64) - pose[:3]) @ Rotation.from_quat(
            pose[3:]
        ).as_matrix()
        mesh = everyday.meshes[d.meta["object_set_indices"][k]].scaled(factors[k])
        assert np.abs(signed_distance(mesh, local)).max(initial=0.0) < 1e-4


def _view_errors(objects, data):
    """Distance (m) of each observed object point to its object's exact surface."""
    err = np.zeros(len(data.points))
    for k in range(len(data.object_poses)):
        sel = data.point_object_ids == k
        pose = data.object_poses[k].astype(np.float64)
        R = Rotation.from_quat(pose[3:]).as_matrix()
        local = (data.points[sel].astype(np.float64) - pose[:3]) @ R
        err[sel] = np.abs(signed_distance(objects.meshes[data.meta["object_set_indices"][k]], local))
    return err


def _cfg(noise: str, renderer: str = "tiny") -> GenConfig:
    cfg = GenConfig()
    cfg.camera = GenConfig.from_dict({"camera": sim_config("small")["camera"]}).camera  # 320 x 240
    cfg.camera.noise, cfg.camera.renderer = noise, renderer
    cfg.scene.min_objects = cfg.scene.max_objects = 3
    cfg.labels.pairs_per_object = 2
    return cfg


@pytest.mark.parametrize("renderer", ["tiny", "auto"])
def test_noiseless_points_lie_on_the_surface_and_normals_face_the_camera(everyday, renderer):
    d = generate_scene(everyday, _cfg("none", renderer), seed=5, index=0)[0]
    obj = d.point_object_ids >= 0
    assert obj.sum() > 300
    err = _view_errors(everyday, d)[obj]
    # pixel-accurate back-projection: a pixel's footprint at 0.7 m is ~2.6 mm, edges smear a little more
    assert np.median(err) < 1e-3, np.quantile(err, [0.5, 0.95])
    assert np.quantile(err, 0.95) < 4e-3, np.quantile(err, [0.5, 0.95])
    floor = ~obj
    assert np.abs(d.points[floor, 2]).max() < 2e-3  # floor points on z = 0 (inside the crop)
    eye = d.camera_pose[:3, 3]
    assert (np.einsum("ij,ij->i", d.normals, eye - d.points) > 0).all()
    assert np.allclose(np.linalg.norm(d.normals, axis=1), 1, atol=1e-4)
    assert np.median(np.abs(d.normals[floor, 2])) > 0.99  # the floor's normals point up
    ws = 0.3
    assert (d.points[:, :2] >= 0).all()
    assert (d.points[:, :2] <= ws).all()


def test_noisy_points_lie_within_noise_of_the_surface(everyday):
    d = generate_scene(everyday, _cfg("dex"), seed=5, index=0)[0]
    obj = d.point_object_ids >= 0
    err = _view_errors(everyday, d)[obj]
    depth = (d.points[obj] - d.camera_pose[:3, 3]) @ d.camera_pose[:3, 2]
    # dex noise: one global Gamma scale (std 3.2%) plus an optional 5 mm field; allow 4 sigma of each
    bound = 4 * 0.0316 * depth + 4 * 0.005
    assert np.mean(err < bound) > 0.99
    assert (d.normals @ np.zeros(3) == 0).all()
    eye = d.camera_pose[:3, 3]
    assert (np.einsum("ij,ij->i", d.normals, eye - d.points) > 0).all()


def test_dex_noise_statistics():
    rng = np.random.default_rng(0)
    depth = np.full((48, 64), 0.6, np.float32)
    draws = np.stack([dex_noise(depth, rng) for _ in range(400)])
    scale = np.median(draws, axis=(1, 2)) / 0.6
    assert abs(scale.mean() - 1) < 0.01
    assert 0.025 < scale.std() < 0.04
    resid = draws - np.median(draws, axis=(1, 2), keepdims=True)
    has_field = resid.std(axis=(1, 2)) > 1e-3
    assert 0.4 < has_field.mean() < 0.6  # the smooth field is added with probability 0.5
    assert 0.002 < resid[has_field].std() < 0.006
    # the field is smooth: neighbouring pixels are strongly correlated
    f = resid[has_field]
    assert np.corrcoef(f[:, :, :-1].ravel(), f[:, :, 1:].ravel())[0, 1] > 0.8


@pytest.mark.parametrize("egl", [False, True])
def test_render_honours_an_off_centre_principal_point(egl):
    cfg = CameraConfig(width=160, height=120, fx=150, fy=150, cx=50.0, cy=80.0)
    K = intrinsics(cfg)
    cid = p.connect(p.DIRECT)
    try:
        if egl and not load_egl(cid):
            pytest.skip("EGL renderer plugin does not load here")
        col = p.createCollisionShape(p.GEOM_SPHERE, radius=0.02, physicsClientId=cid)
        vis = p.createVisualShape(p.GEOM_SPHERE, radius=0.02, physicsClientId=cid)
        centre = np.array([0.05, -0.03, 0.0])
        p.createMultiBody(0, col, vis, basePosition=centre.tolist(), physicsClientId=cid)
        pose = look_at(np.array([0.0, 0.0, 0.5]), np.array([0.0, 0.0, 0.0]))
        depth, seg = render(cid, pose, K, cfg, egl=egl)
    finally:
        p.disconnect(cid)
    pts = back_project(depth, K, pose)[(seg >= 0).reshape(-1)]
    assert len(pts) > 30
    r = np.linalg.norm(pts - centre, axis=1)
    assert np.median(np.abs(r - 0.02)) < 1.5e-3  # TinyRenderer tessellates the sphere
    # algebraic sphere fit: |x|^2 = 2 c.x + (r^2 - |c|^2); one pixel here is 3.3 mm at 0.5 m
    A = np.column_stack([2 * pts, np.ones(len(pts))])
    c_fit = np.linalg.lstsq(A, (pts**2).sum(1), rcond=None)[0][:3]
    assert np.abs(c_fit[:2] - centre[:2]).max() < 6e-4, c_fit
