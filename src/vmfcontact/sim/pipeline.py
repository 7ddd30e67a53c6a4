"""One scene end to end: objects -> settled scene -> noisy views -> ground truth and grasps -> SceneData.

Scene i depends only on (seed, i): its generator is ``SeedSequence([seed, i])``, split into independent
streams for the layout, the views and the labels, and it runs in its own fresh pybullet client.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import numpy as np

from .. import __version__
from ..data.scene import SceneData
from ..geometry.normals import estimate_normals
from ..geometry.support import correct_depth_scale, fit_support_plane
from ..gripper import FRANKA, Gripper
from .bullet import p
from .camera import CameraConfig, back_project, dex_noise, intrinsics, render, sample_pose
from .labels import LabelConfig, ground_truth_points, label_grasps
from .objects import ObjectSet
from .scene import SceneConfig, SimScene, build_scene


@dataclass
class GenConfig:
    """Everything that defines a generated scene besides the object set, seed and index."""

    scene: SceneConfig = field(default_factory=SceneConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    labels: LabelConfig = field(default_factory=LabelConfig)
    num_views: int = 1
    max_points: int | None = 20000  # random subset of the cropped cloud; None keeps all
    keep_background: bool = True  # keep floor points (point_object_ids = -1)
    normal_knn: int = 30
    # undo the view's depth scale from the fitted table plane (true height z = 0)
    depth_correction: bool = True

    @staticmethod
    def from_dict(d: Mapping[str, Any]) -> GenConfig:
        """Build from nested dicts, with a clear error for an unknown option."""
        d = dict(d)
        sub = {"scene": SceneConfig, "camera": CameraConfig, "labels": LabelConfig}
        kwargs: dict[str, Any] = {}
        allowed = {f.name for f in fields(GenConfig)}
        for key, value in d.items():
            if key not in allowed:
                raise ValueError(f"unknown option sim.{key}; allowed: {sorted(allowed)}")
            if key in sub:
                cls = sub[key]
                names = {f.name for f in fields(cls)}
                bad = set(value) - names
                if bad:
                    raise ValueError(f"unknown option(s) sim.{key}.{sorted(bad)}; allowed: {sorted(names)}")
                value = dict(value)
                if "target" in value:
                    value["target"] = tuple(value["target"])
                kwargs[key] = cls(**value)
            else:
                kwargs[key] = value
        return GenConfig(**kwargs)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def observe(
    scene: SimScene, cfg: GenConfig, K: np.ndarray, rng: np.random.Generator, egl: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One view: a random camera pose ``(4,4)``, and the observed points ``(P,3)`` m (noisy depth,
    back-projected, depth scale corrected from the table plane when ``cfg.depth_correction``, cropped to
    the workspace, subsampled), their normals ``(P,3)`` facing the camera and object ids ``(P,)`` (-1: floor).

    The correction is what a calibrated real setup does (``vmfcontact.geometry.support``): the table is fitted
    by RANSAC in the view and its known height (z = 0) fixes the image's depth scale, so clouds and the
    world-frame labels agree up to the remaining non-uniform noise."""
    cam = cfg.camera
    pose = sample_pose(cam, rng)
    depth, seg = render(scene.client, pose, K, cam, egl)
    valid = (depth < cam.far * 0.999).reshape(-1)  # background reads "far"
    if cam.noise == "dex":
        depth = dex_noise(depth, rng)
    pts = back_project(depth, K, pose)
    if cfg.depth_correction:
        plane = fit_support_plane(pts[valid], seed=int(rng.integers(2**31)))
        if plane is not None:
            pts = correct_depth_scale(pts, pose[:3, 3], plane, 0.0)[0]
    body_to_obj = {b: k for k, b in enumerate(scene.bodies)}
    bodies, inverse = np.unique(seg.reshape(-1), return_inverse=True)
    obj = np.array([body_to_obj.get(int(b), -1) for b in bodies], dtype=np.int64)[inverse]
    s = cfg.scene.workspace
    inside = (
        valid & (pts[:, :2] >= 0).all(1) & (pts[:, :2] <= s).all(1) & (pts[:, 2] >= -0.02) & (pts[:, 2] <= s)
    )
    if not cfg.keep_background:
        inside &= obj >= 0
    keep = np.flatnonzero(inside)
    if cfg.max_points is not None and len(keep) > cfg.max_points:
        keep = np.sort(rng.choice(keep, cfg.max_points, replace=False))
    pts, obj = pts[keep], obj[keep]
    if len(pts) >= cfg.normal_knn:
        normals = estimate_normals(pts, pose[:3, 3], cfg.normal_knn)
    else:  # too few points for a local plane: face the camera
        normals = pose[:3, 3] - pts
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return pose, pts, normals, obj


def generate_scene(
    objects: ObjectSet,
    cfg: GenConfig,
    seed: int,
    index: int,
    timings: dict[str, float] | None = None,
    gripper: Gripper = FRANKA,
) -> list[SceneData]:
    """Generate scene ``index`` of a dataset seeded ``seed``: one SceneData per view, labelled for
    ``gripper`` (recorded in each view's ``meta["gripper"]``).

    ``timings`` (if given) accumulates seconds spent in "physics", "rendering" and "labelling".
    """
    timings = {} if timings is None else timings
    rng_scene, rng_view, rng_label = (
        np.random.default_rng(s) for s in np.random.SeedSequence([seed, index]).spawn(3)
    )
    t0 = time.perf_counter()
    cam = cfg.camera
    scene = build_scene(objects, cfg.scene, rng_scene, egl=cam.renderer != "tiny")
    try:
        t1 = time.perf_counter()
        timings["physics"] = timings.get("physics", 0.0) + t1 - t0 - scene.egl_seconds
        timings["rendering"] = timings.get("rendering", 0.0) + scene.egl_seconds
        egl = scene.egl
        if cam.renderer == "egl" and not egl:
            raise RuntimeError(
                "camera.renderer=egl but pybullet's EGL plugin did not load (use auto or tiny)"
            )
        K = intrinsics(cam)
        views = [observe(scene, cfg, K, rng_view, egl) for _ in range(cfg.num_views)]
        t2 = time.perf_counter()
        timings["rendering"] = timings.get("rendering", 0.0) + t2 - t1

        gt, gt_n, gt_ids = ground_truth_points(scene, cfg.labels.gt_points, rng_label)
        grasps, _ = label_grasps(scene, cfg.labels, rng_label, gripper=gripper)
        timings["labelling"] = timings.get("labelling", 0.0) + time.perf_counter() - t2

        specs = [objects.objects[i] for i in scene.object_index]
        meta = {
            "generator_version": __version__,
            "object_set": objects.name,
            "object_names": [s.name for s in specs],
            "object_meshes": [s.mesh for s in specs],
            "object_scales": [[v * scene.scale(k) for v in s.scale] for k, s in enumerate(specs)],
            # each object's factor on its set's mesh (scene.scale_range; 1: the set's own size)
            "object_scale_factors": [scene.scale(k) for k in range(len(specs))],
            "object_set_indices": [int(i) for i in scene.object_index],
            "seed": int(seed),
            "scene_index": int(index),
            "num_views": int(cfg.num_views),
            "layout": cfg.scene.layout,
            "noise": cam.noise,
            "renderer": "egl" if egl else "tiny",
            "image_size": [cam.width, cam.height],
            "physics_steps": int(scene.steps),
            "gripper": gripper.to_dict(),
        }
        poses = scene.poses7()
        out = []
        for v, (pose, pts, normals, obj) in enumerate(views):
            out.append(
                SceneData(
                    points=pts,
                    normals=normals,
                    point_object_ids=obj,
                    gt_points=gt,
                    gt_normals=gt_n,
                    gt_object_ids=gt_ids,
                    grasp_contacts=grasps.contacts,
                    grasp_baselines=grasps.baselines,
                    grasp_approaches=grasps.approaches,
                    grasp_widths=grasps.widths,
                    grasp_scores=grasps.scores,
                    grasp_object_ids=grasps.object_ids,
                    camera_pose=pose,
                    intrinsics=K,
                    object_poses=poses,
                    meta={**meta, "view_index": v},
                )
            )
        return out
    finally:
        scene.close()


def scale_factors(data: SceneData) -> list[float]:
    """Each object's scale factor on its set's mesh (``sim.scene.scale_range``); 1 in files from before it."""
    return list(data.meta.get("object_scale_factors") or [1.0] * len(data.meta["object_set_indices"]))


def rebuild_scene(data: SceneData, objects: ObjectSet, with_floor: bool = True) -> tuple[int, list[int]]:
    """Recreate a stored scene's objects at their stored poses in a fresh client (for grasp trials and
    checks). Returns the client and the body of each object (in the file's object order).

    Only the floor is rebuilt: this matches scenes made with ``scene.remove_bin=true`` (the default).
    """
    from .scene import add_floor, add_object, new_client

    cid = new_client()
    p.setTimeStep(1.0 / 240.0, physicsClientId=cid)
    if with_floor:
        add_floor(cid)
    bodies = []
    indices = data.meta["object_set_indices"]
    for i, f, pose in zip(indices, scale_factors(data), data.object_poses.astype(np.float64)):
        spec, mesh = objects.objects[i], objects.meshes[i].scaled(f)
        bodies.append(add_object(cid, mesh, pose[:3], pose[3:], spec.mass, spec.friction))
    return cid, bodies


def restore_scene(data: SceneData, objects: ObjectSet) -> SimScene:
    """A stored scene as a live :class:`SimScene` (objects at their stored poses, the floor), e.g. to
    execute grasps in it with ``vmfcontact.sim.clearing.attempt_grasp``. Close it when done."""
    from .scene import SceneConfig, add_floor

    cid, bodies = rebuild_scene(data, objects, with_floor=False)
    floor = add_floor(cid)
    return SimScene(
        scales={b: float(f) for b, f in zip(bodies, scale_factors(data)) if f != 1.0},
        client=cid,
        objects=objects,
        bodies=list(bodies),
        object_index=[int(i) for i in data.meta["object_set_indices"]],
        statics=[floor],
        config=SceneConfig(),
    )
