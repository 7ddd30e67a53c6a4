"""The scene file: one ``.npz`` per (scene, view), versioned, written atomically, validated on load.

All arrays are in one world frame (z up), metres, float32 (ids int32):

===================  =======  ==========================================================================
name                 shape    meaning
===================  =======  ==========================================================================
points               (P,3)    observed points: noisy depth back-projected, cropped to the workspace
normals              (P,3)    unit normals of ``points``, oriented towards the camera
point_object_ids     (P,)     object index of each point, -1 for the floor / background
gt_points            (Q,3)    uniform samples of every object's surface at its final pose ("complete")
gt_normals           (Q,3)    their outward unit normals
gt_object_ids        (Q,)     their object indices
grasp_contacts       (G,3)    contact points (both contacts of every grasp)
grasp_baselines      (G,3)    unit, from the contact towards the opposite contact
grasp_approaches     (G,3)    unit, perpendicular to the baseline, from the hand towards the object
grasp_widths         (G,)     contact distance, in (0, the gripper's opening] (Franka: 0.08)
grasp_scores         (G,)     in [0, 1] (friction-cone margin, see ``vmfcontact.sim.labels``)
grasp_object_ids     (G,)     object index of each grasp
camera_pose          (4,4)    camera to world, OpenCV axes (x right, y down, z forward)
intrinsics           (3,3)    pinhole K in pixels
object_poses         (K,7)    object to world: position, quaternion xyzw
===================  =======  ==========================================================================

Metadata (``SceneData.meta``, stored as JSON): ``format_version``, ``generator_version``, ``object_set``,
``object_names``, ``object_meshes``, ``object_scales`` (per axis, mesh file to metres, scene factor
included), ``object_scale_factors`` (each object's factor on its set's mesh, ``sim.scene.scale_range``; absent
in files from before it: 1), ``seed``, ``scene_index``, ``view_index``, ``num_views``, ``layout``, ``noise``,
``image_size``, ``gripper`` (the hand the grasps are labelled for,
:meth:`vmfcontact.gripper.Gripper.to_dict`; absent in files from before it was configurable: Franka).

Several views of one scene are stored as several files (``scene_000012_v01.npz``), each with the
scene's full ground truth and grasps; the grasps and ``gt_*`` arrays of the views of a scene are equal.
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from vmfcontact.gripper import Gripper, GripperError, gripper_from_config
from vmfcontact.io import atomic_open

FORMAT_VERSION = 1

_FLOAT_SHAPES: dict[str, tuple] = {
    "points": ("P", 3),
    "normals": ("P", 3),
    "gt_points": ("Q", 3),
    "gt_normals": ("Q", 3),
    "grasp_contacts": ("G", 3),
    "grasp_baselines": ("G", 3),
    "grasp_approaches": ("G", 3),
    "grasp_widths": ("G",),
    "grasp_scores": ("G",),
    "camera_pose": (4, 4),
    "intrinsics": (3, 3),
    "object_poses": ("K", 7),
}
_INT_SHAPES: dict[str, tuple] = {
    "point_object_ids": ("P",),
    "gt_object_ids": ("Q",),
    "grasp_object_ids": ("G",),
}
_META_KEYS = (
    "format_version",
    "generator_version",
    "object_set",
    "object_names",
    "object_scales",
    "seed",
    "scene_index",
    "view_index",
)


class SceneFileError(ValueError):
    """A scene file that is missing, truncated, corrupt or inconsistent; the message names the file."""


@dataclass
class SceneData:
    """One view of one scene (see the module docstring for every field's shape and meaning)."""

    points: np.ndarray
    normals: np.ndarray
    point_object_ids: np.ndarray
    gt_points: np.ndarray
    gt_normals: np.ndarray
    gt_object_ids: np.ndarray
    grasp_contacts: np.ndarray
    grasp_baselines: np.ndarray
    grasp_approaches: np.ndarray
    grasp_widths: np.ndarray
    grasp_scores: np.ndarray
    grasp_object_ids: np.ndarray
    camera_pose: np.ndarray
    intrinsics: np.ndarray
    object_poses: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def gripper(self) -> Gripper:
        """The gripper the grasps are labelled for (``meta["gripper"]``; Franka when absent)."""
        try:
            return gripper_from_config(self.meta.get("gripper"), "meta.gripper")
        except GripperError as e:
            raise SceneFileError(str(e)) from e

    def arrays(self) -> dict[str, np.ndarray]:
        """The array fields by name."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "meta"}

    def __post_init__(self) -> None:
        for name in _FLOAT_SHAPES:
            setattr(self, name, np.asarray(getattr(self, name), dtype=np.float32))
        for name in _INT_SHAPES:
            setattr(self, name, np.asarray(getattr(self, name), dtype=np.int32))


def scene_filename(index: int, view: int = 0) -> str:
    """File name of a (scene, view): ``scene_000012_v00.npz``."""
    return f"scene_{index:06d}_v{view:02d}.npz"


def validate_scene(data: SceneData, name: str = "scene") -> None:
    """Check shapes, dtypes, finiteness and the geometric invariants.

    Raises ``SceneFileError`` naming ``name``.
    """

    def fail(msg: str) -> None:
        raise SceneFileError(f"{name}: {msg}")

    arrays = data.arrays()
    dims: dict[str, int] = {}
    for key, shape in {**_FLOAT_SHAPES, **_INT_SHAPES}.items():
        a = arrays[key]
        if a.ndim != len(shape):
            fail(f"{key} has shape {a.shape}, expected {shape}")
        for n, s in zip(a.shape, shape):
            if isinstance(s, str):
                if dims.setdefault(s, n) != n:
                    fail(f"{key} has {n} rows, other arrays of size {s} have {dims[s]}")
            elif n != s:
                fail(f"{key} has shape {a.shape}, expected {shape}")
        if not np.isfinite(a).all():
            fail(f"{key} has NaN or infinite values")
    for key in ("normals", "gt_normals", "grasp_baselines", "grasp_approaches"):
        n = np.linalg.norm(arrays[key], axis=-1)
        if len(n) and np.abs(n - 1).max() > 1e-3:
            fail(f"{key} are not unit vectors (norm off by {np.abs(n - 1).max():.2g})")
    if len(data.grasp_widths):
        dot = np.abs(np.einsum("ij,ij->i", data.grasp_baselines, data.grasp_approaches)).max()
        if dot > 1e-3:
            fail(f"grasp_approaches not perpendicular to grasp_baselines (|dot| up to {dot:.2g})")
        try:
            opening = data.gripper.max_width
        except SceneFileError as e:
            fail(str(e))
        if not ((data.grasp_widths > 0) & (data.grasp_widths <= opening + 1e-6)).all():
            fail(f"grasp_widths outside (0, {opening}] (gripper {data.gripper.name}'s opening)")
        if not ((data.grasp_scores >= 0) & (data.grasp_scores <= 1)).all():
            fail("grasp_scores outside [0, 1]")
    K = dims.get("K", 0)
    for key, lo in (("point_object_ids", -1), ("gt_object_ids", 0), ("grasp_object_ids", 0)):
        ids = arrays[key]
        if len(ids) and (ids.min() < lo or ids.max() >= K):
            fail(f"{key} outside [{lo}, {K}) for {K} objects")
    T = data.camera_pose.astype(np.float64)
    if np.abs(T[:3, :3] @ T[:3, :3].T - np.eye(3)).max() > 1e-4 or np.abs(T[3] - [0, 0, 0, 1]).max() > 1e-6:
        fail("camera_pose is not a rigid transform")
    if data.intrinsics[0, 0] <= 0 or data.intrinsics[1, 1] <= 0:
        fail("intrinsics have non-positive focal lengths")
    missing = [k for k in _META_KEYS if k not in data.meta]
    if missing:
        fail(f"metadata lacks {missing}")
    if data.meta["format_version"] != FORMAT_VERSION:
        fail(f"format_version {data.meta['format_version']} is not the supported {FORMAT_VERSION}")
    if len(data.meta["object_names"]) != K:
        fail(f"{len(data.meta['object_names'])} object names for {K} object poses")


def save_scene(path: str | os.PathLike, data: SceneData, compress: bool = False) -> Path:
    """Validate and write ``data`` to ``path`` atomically (temporary file in the same folder, then rename)."""
    path = Path(path)
    meta = {"format_version": FORMAT_VERSION, **data.meta}
    validate_scene(replace(data, meta=meta), str(path))
    with atomic_open(path, hidden=True) as f:  # .<name>.tmp-<pid>: not a scene_*.npz while written
        (np.savez_compressed if compress else np.savez)(f, **data.arrays(), meta=np.array(json.dumps(meta)))
    return path


def load_scene(path: str | os.PathLike, validate: bool = True) -> SceneData:
    """Read a scene file; raises ``SceneFileError`` naming the file if it is missing, truncated, corrupt or
    (with ``validate``) inconsistent."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            raw = {k: z[k] for k in z.files}
    except FileNotFoundError as e:
        raise SceneFileError(f"{path}: no such scene file") from e
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError) as e:
        raise SceneFileError(f"{path}: truncated or corrupt scene file ({type(e).__name__}: {e})") from e
    names = [f.name for f in fields(SceneData) if f.name != "meta"]
    missing = [n for n in names + ["meta"] if n not in raw]
    if missing:
        raise SceneFileError(f"{path}: missing arrays {missing}")
    try:
        meta = json.loads(str(raw["meta"]))
    except json.JSONDecodeError as e:
        raise SceneFileError(f"{path}: corrupt metadata ({e})") from e
    data = SceneData(**{n: raw[n] for n in names}, meta=meta)
    if validate:
        validate_scene(data, str(path))
    return data
