"""Clutter scenes in pybullet: a floor, a temporary bin, objects dropped in a pile or placed upright.

World frame: z up, metres; the workspace is the box ``[0, size]^2 x [0, size]`` with the floor's top at
z = 0 (as in VGN/GIGA). Every scene lives in its own ``p.DIRECT`` client, so scene i depends only on
the random generator it is given.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from .bullet import p
from .mesh import Mesh, write_obj
from .objects import ObjectSet


@dataclass
class SceneConfig:
    """Scene layout options (lengths in metres, times in simulator steps of ``time_step`` s)."""

    layout: str = "pile"  # "pile" (dropped into a bin, then settled) or "packed" (placed upright)
    min_objects: int = 3
    max_objects: int = 5
    workspace: float = 0.3  # side of the workspace cube
    bin_size: float = 0.15  # inner side of the drop bin (pile)
    remove_bin: bool = True  # lift the bin away after the pile settles (VGN/GIGA), leaving a heap
    time_step: float = 1.0 / 240.0
    max_settle_steps: int = 1200
    rest_linear: float = 0.005  # m/s: at rest below this
    rest_angular: float = 0.05  # rad/s
    sample_with_replacement: bool = False
    # each dropped or placed object scaled by a factor drawn uniformly from [lo, hi] (VGN: 0.8-1.0 for piles,
    # 0.7-0.9 packed); None: the object set's own sizes (no random number drawn)
    scale_range: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if self.scale_range is not None:
            lo, hi = (float(v) for v in self.scale_range)
            if not (np.isfinite([lo, hi]).all() and 0 < lo <= hi):
                raise ValueError(
                    f"scene.scale_range must be [lo, hi] with 0 < lo <= hi, got {self.scale_range}"
                )
            self.scale_range = (lo, hi)
        if self.layout not in ("pile", "packed"):
            raise ValueError(f"scene.layout must be 'pile' or 'packed', got {self.layout!r}")
        if not 1 <= self.min_objects <= self.max_objects:
            raise ValueError(
                f"need 1 <= scene.min_objects <= scene.max_objects, got {self.min_objects}, "
                f"{self.max_objects}"
            )


@dataclass
class SimScene:
    """A settled scene in a live pybullet client.

    ``bodies[k]`` is the pybullet id of object k, ``object_index[k]`` its index in the object set,
    ``statics`` the floor (and bin walls, if kept). ``steps`` counts simulation steps taken.
    """

    client: int
    objects: ObjectSet
    bodies: list[int] = field(default_factory=list)
    object_index: list[int] = field(default_factory=list)
    statics: list[int] = field(default_factory=list)
    walls: list[int] = field(default_factory=list)
    steps: int = 0
    config: SceneConfig = field(default_factory=SceneConfig)
    egl: bool = False  # the EGL renderer plugin is loaded in this client
    egl_seconds: float = 0.0  # time spent loading it (a rendering cost, ~0.2 s a client here)
    scales: dict[int, float] = field(default_factory=dict)  # body id -> its scale factor (absent: 1)

    def scale(self, k: int) -> float:
        """Object k's scale factor relative to its object set's mesh (``SceneConfig.scale_range``)."""
        return self.scales.get(self.bodies[k], 1.0)

    def mesh(self, k: int) -> Mesh:
        """Mesh of object k (object frame), at its scale."""
        return self.objects.meshes[self.object_index[k]].scaled(self.scale(k))

    def pose(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Object k's pose: rotation matrix ``(3,3)`` and position ``(3,)`` m (object to world)."""
        pos, quat = p.getBasePositionAndOrientation(self.bodies[k], physicsClientId=self.client)
        return Rotation.from_quat(quat).as_matrix(), np.asarray(pos)

    def poses7(self) -> np.ndarray:
        """All object poses ``(K,7)``: position (m) then quaternion xyzw."""
        rows = []
        for b in self.bodies:
            pos, quat = p.getBasePositionAndOrientation(b, physicsClientId=self.client)
            rows.append([*pos, *quat])
        return np.asarray(rows, dtype=np.float64).reshape(-1, 7)

    def close(self) -> None:
        """Disconnect the client."""
        from .camera import quiet_stdout

        if p.isConnected(self.client):
            with quiet_stdout():  # the EGL plugin prints on unload
                p.disconnect(self.client)


def new_client() -> int:
    """A fresh headless pybullet client with gravity."""
    cid = p.connect(p.DIRECT)
    p.setGravity(0, 0, -9.81, physicsClientId=cid)
    return cid


def add_floor(cid: int, size: float = 1.0) -> int:
    """A static floor box whose top face is z = 0."""
    he = [size / 2, size / 2, 0.005]
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=he, physicsClientId=cid)
    vis = p.createVisualShape(p.GEOM_BOX, halfExtents=he, physicsClientId=cid)
    body = p.createMultiBody(0, col, vis, basePosition=[0.15, 0.15, -0.005], physicsClientId=cid)
    p.changeDynamics(body, -1, lateralFriction=1.0, physicsClientId=cid)
    return body


def add_bin(cid: int, centre: tuple[float, float], inner: float, height: float = 0.2) -> list[int]:
    """Four static walls around a square of side ``inner`` m centred at ``centre``."""
    t = 0.01
    walls = []
    for axis in (0, 1):
        for sign in (-1, 1):
            he = [t / 2, inner / 2 + t, height / 2] if axis == 0 else [inner / 2 + t, t / 2, height / 2]
            pos = [centre[0], centre[1], height / 2]
            pos[axis] += sign * (inner / 2 + t / 2)
            col = p.createCollisionShape(p.GEOM_BOX, halfExtents=he, physicsClientId=cid)
            walls.append(p.createMultiBody(0, col, -1, basePosition=pos, physicsClientId=cid))
    return walls


def add_object(
    cid: int, mesh: Mesh, pos, quat, mass: float, friction: float, cache: dict | None = None
) -> int:
    """Create a dynamic body from a mesh's convex pieces (collision and visual share one OBJ)."""
    key = mesh.digest()
    if cache is not None and key in cache:
        col, vis = cache[key]
    else:
        fname = write_obj(mesh)
        col = p.createCollisionShape(p.GEOM_MESH, fileName=fname, physicsClientId=cid)
        vis = p.createVisualShape(p.GEOM_MESH, fileName=fname, physicsClientId=cid)
        if cache is not None:
            cache[key] = (col, vis)
    body = p.createMultiBody(
        mass, col, vis, basePosition=list(pos), baseOrientation=list(quat), physicsClientId=cid
    )
    p.changeDynamics(
        body, -1, lateralFriction=friction, rollingFriction=0.0, spinningFriction=0.001, physicsClientId=cid
    )
    return body


def settle(scene: SimScene, max_steps: int | None = None) -> int:
    """Step until every object rests (checked every 24 steps) or ``max_steps``; returns steps taken."""
    cfg = scene.config
    max_steps = cfg.max_settle_steps if max_steps is None else max_steps
    n = 0
    while n < max_steps:
        for _ in range(24):
            p.stepSimulation(physicsClientId=scene.client)
        n += 24
        resting = True
        for b in scene.bodies:
            lin, ang = p.getBaseVelocity(b, physicsClientId=scene.client)
            if np.linalg.norm(lin) > cfg.rest_linear or np.linalg.norm(ang) > cfg.rest_angular:
                resting = False
                break
        if resting:
            break
    scene.steps += n
    return n


def remove_escaped(scene: SimScene) -> list[int]:
    """Remove objects whose centre left the workspace; returns the removed set indices."""
    s = scene.config.workspace
    gone = []
    for k in reversed(range(len(scene.bodies))):
        pos, _ = p.getBasePositionAndOrientation(scene.bodies[k], physicsClientId=scene.client)
        if not (0 <= pos[0] <= s and 0 <= pos[1] <= s and -0.01 <= pos[2] <= s):
            p.removeBody(scene.bodies[k], physicsClientId=scene.client)
            gone.append(scene.object_index.pop(k))
            scene.bodies.pop(k)
    return gone


def _penetrates(cid: int, body: int, others: list[int]) -> bool:
    return any(pt[8] < -1e-3 for o in others for pt in p.getClosestPoints(body, o, 0.0, physicsClientId=cid))


def build_scene(
    objects: ObjectSet, cfg: SceneConfig, rng: np.random.Generator, egl: bool = False
) -> SimScene:
    """Create, populate and settle a scene in a fresh client (the caller closes it).

    With ``egl`` the EGL renderer plugin is loaded first (it only draws bodies created after it loads);
    ``scene.egl`` says whether it did.
    """
    from .camera import load_egl

    cid = new_client()
    p.setTimeStep(cfg.time_step, physicsClientId=cid)
    t0 = time.perf_counter()
    scene = SimScene(client=cid, objects=objects, config=cfg, egl=egl and load_egl(cid))
    scene.egl_seconds = time.perf_counter() - t0
    scene.statics.append(add_floor(cid))
    n = int(rng.integers(cfg.min_objects, cfg.max_objects + 1))
    replace = cfg.sample_with_replacement or n > len(objects)
    picks = rng.choice(len(objects), size=n, replace=replace)
    c = cfg.workspace / 2
    cache: dict = {}

    def draw_scale() -> float:  # no draw without a range: the scenes of every earlier seed stay the same
        return 1.0 if cfg.scale_range is None else float(rng.uniform(*cfg.scale_range))

    if cfg.layout == "pile":
        scene.walls = add_bin(cid, (c, c), cfg.bin_size)
        z = 0.05
        for i in picks:
            factor = draw_scale()
            mesh, spec = objects.meshes[i].scaled(factor), objects.objects[i]
            half = float(np.linalg.norm(mesh.extent)) / 2
            z += half
            xy = c + rng.uniform(-1, 1, 2) * max(cfg.bin_size / 2 - half, 0.0) * 0.8
            quat = Rotation.random(random_state=rng).as_quat()
            body = add_object(cid, mesh, [xy[0], xy[1], z], quat, spec.mass, spec.friction, cache)
            scene.bodies.append(body)
            scene.object_index.append(int(i))
            if factor != 1.0:
                scene.scales[body] = factor
            z += half + 0.01
        settle(scene)
        if cfg.remove_bin:
            for w in scene.walls:
                p.removeBody(w, physicsClientId=cid)
            scene.walls = []
            settle(scene)
        else:
            scene.statics += scene.walls
    else:  # packed: upright (the mesh's own orientation), random yaw, no overlap
        for i in picks:
            factor = draw_scale()
            mesh, spec = objects.meshes[i].scaled(factor), objects.objects[i]
            for _ in range(12):
                yaw = rng.uniform(0, 2 * np.pi)
                quat = Rotation.from_euler("z", yaw).as_quat()
                r = float(np.linalg.norm(mesh.extent[:2])) / 2
                xy = rng.uniform(r, cfg.workspace - r, 2) if cfg.workspace > 2 * r else np.array([c, c])
                z = -mesh.vertices[:, 2].min() + 0.002
                body = add_object(cid, mesh, [xy[0], xy[1], z], quat, spec.mass, spec.friction, cache)
                if not _penetrates(cid, body, scene.bodies):
                    scene.bodies.append(body)
                    scene.object_index.append(int(i))
                    if factor != 1.0:
                        scene.scales[body] = factor
                    break
                p.removeBody(body, physicsClientId=cid)
        settle(scene)
    remove_escaped(scene)
    return scene
