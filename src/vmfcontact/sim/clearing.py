"""The simulated bin-clearing benchmark (VGN/GIGA protocol) with a free-floating hand (any gripper).

A round: ``objects_per_round`` objects are dropped in a pile (or placed packed) in a fresh pybullet client;
then, until the workspace is empty, the policy proposes no grasp, or two attempts in a row fail: one noisy
single view -> the policy's grasp -> the hand, fully open (``pregrasp_clearance``: None; a number opens it to
the grasp's width plus that), comes in along the approach from ``approach_clearance`` m back (any contact
on the way in is a failed attempt: "collision"), closes, lifts by ``lift`` m; success when
an object is lifted and held between both fingers ("held", the object is removed), else "dropped". The
remaining objects settle; objects that leave the workspace are removed (not counted as cleared).

Rates (pooled over rounds): success rate = successes / attempts; clearing rate = objects cleared / placed.

Reproducible: round r depends only on (seed, r) (``SeedSequence([seed, r])`` streams for the layout, the
views and the policy), and every round runs in its own fresh client.

Policies (anything with ``propose(observation, rng) -> Grasps | None``, :class:`GraspPolicy`): the model,
oracle and random ones live with the clearing application, :mod:`vmfcontact.clear`.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, replace
from typing import Any, NamedTuple, Protocol

import numpy as np

from ..grasp import Grasps
from ..gripper import FRANKA, Gripper
from ..io import atomic_path
from .bullet import p
from .camera import intrinsics, look_at, render_rgb
from .gripper import SimHand, grasp_and_lift, hand_pose_from_grasp_pose
from .objects import ObjectSet
from .pipeline import GenConfig, observe
from .scene import SimScene, build_scene, remove_escaped, settle

__all__ = [
    "ClearingConfig",
    "Observation",
    "GraspPolicy",
    "attempt_grasp",
    "GraspAttempt",
    "trial_grasps",
    "open_round",
    "run_round",
    "object_under",
    "run_clearing",
    "save_frames",
]


@dataclass
class ClearingConfig:
    """Protocol options (lengths in metres). ``sim`` holds the scene, camera and label options, kept as
    given; every round's scene has ``objects_per_round`` objects (:meth:`round_sim`). ``gripper``: the hand
    that executes the grasps."""

    objects_per_round: int = 5
    max_consecutive_failures: int = 2
    lift: float = 0.1
    approach_clearance: float = 0.05  # the hand comes in along the approach from this far back
    # opening on the way in: the full opening (None, VGN), or min(width + clearance, full opening)
    pregrasp_clearance: float | None = None
    max_attempts: int = 50  # a safety cap per round (the protocol ends rounds long before)
    sim: GenConfig = field(default_factory=GenConfig)
    gripper: Gripper = FRANKA

    def __post_init__(self) -> None:
        if self.objects_per_round < 1 or self.max_consecutive_failures < 1:
            raise ValueError("objects_per_round and max_consecutive_failures must be >= 1")

    def round_sim(self) -> GenConfig:
        """The simulation settings a round uses: ``sim`` with ``objects_per_round`` objects in the scene."""
        n = self.objects_per_round
        return replace(self.sim, scene=replace(self.sim.scene, min_objects=n, max_objects=n))


@dataclass
class Observation:
    """One view: points, normals ``(P, 3)`` (world, m; normals towards the camera), object ids ``(P,)``
    (-1 floor; for analysis only), camera_pose ``(4, 4)``, and the live scene (for the oracle only)."""

    points: np.ndarray
    normals: np.ndarray
    object_ids: np.ndarray
    camera_pose: np.ndarray
    scene: SimScene


class GraspPolicy(Protocol):
    """``propose(observation, rng) -> Grasps`` (:class:`vmfcontact.grasp.Grasps`) of length 1, or None when it
    has no grasp to offer."""

    name: str

    def propose(self, obs: Observation, rng: np.random.Generator) -> Grasps | None: ...


class GraspAttempt(NamedTuple):
    """What :func:`attempt_grasp` saw: ``outcome``, the held ``object`` (its index in the object set, or
    None), ``frame`` (an RGB picture or None) and, for a collision, ``hit``: what the hand touched on the way
    in, object-set indices with -1 for the floor (and walls)."""

    outcome: str
    object: int | None
    frame: np.ndarray | None
    hit: tuple[int, ...] = ()


def attempt_grasp(
    scene: SimScene, grasp: Grasps, cfg: ClearingConfig, record: bool = False, remove_held: bool = True
) -> GraspAttempt:
    """Execute ``grasp`` (length 1) in the scene (see :class:`GraspAttempt` for what comes back).

    outcome: "held" (the object is lifted and held; it is then removed from the scene unless not
    ``remove_held``), "collision" (the hand touches something while coming in; nothing moves), "dropped"
    (closed and lifted, nothing held). frame: an RGB picture ``(H, W, 3)`` uint8 of the hand after the lift
    when ``record``.
    """
    cid = scene.client
    R, t = hand_pose_from_grasp_pose(grasp.poses[0])
    w = float(grasp.widths[0])
    pre = float(cfg.gripper.pregrasp_opening(w, cfg.pregrasp_clearance))
    everything = set(scene.bodies) | set(scene.statics)
    hand = SimHand(cid, dynamic=True, visual=record, gripper=cfg.gripper)
    frame = None
    try:
        for back in np.linspace(cfg.approach_clearance, 0.0, 6):  # the way in, checked at 1 cm steps
            hand.set_pose(R, t - back * R[:, 2], pre)
            near = hand.overlapping(everything)
            if hand.collides(near):
                if record:
                    frame = _snapshot(scene)
                index = dict(zip(scene.bodies, scene.object_index))
                hit = tuple(sorted({index.get(b, -1) for b in near if hand.collides([b])}))
                return GraspAttempt("collision", None, frame, hit)
        held = grasp_and_lift(cid, hand, R, t, pre, list(scene.bodies), cfg.lift)
        if record:
            frame = _snapshot(scene)
    finally:
        hand.remove()
    if held is None:
        return GraspAttempt("dropped", None, frame)
    k = scene.bodies.index(held)
    if not remove_held:
        return GraspAttempt("held", scene.object_index[k], frame)
    p.removeBody(held, physicsClientId=cid)
    scene.bodies.pop(k)
    return GraspAttempt("held", scene.object_index.pop(k), frame)


def object_under(points: np.ndarray, object_ids: np.ndarray, contact: np.ndarray) -> int:
    """The object a grasp aims at: the id (an index into ``scene.bodies``; -1: the floor) of the observed
    point nearest to its ``contact`` (m). points ``(P, 3)``, object_ids ``(P,)``."""
    return int(object_ids[np.argmin(np.linalg.norm(points - contact, axis=1))])


def _snapshot(scene: SimScene, width: int = 320, height: int = 240) -> np.ndarray:
    from .camera import CameraConfig

    cam = CameraConfig(width=width, height=height, fx=width * 0.9, fy=width * 0.9)
    s = scene.config.workspace
    pose = look_at(np.array([s / 2, -0.9 * s, 1.3 * s]), np.array([s / 2, s / 2, 0.04]))
    return render_rgb(scene.client, pose, cam, scene.egl)


def trial_grasps(scene: SimScene, grasps: Grasps, cfg: ClearingConfig) -> list[str]:
    """The outcome of each of ``grasps`` (:func:`attempt_grasp`'s "held" | "dropped" | "collision") when it
    is executed alone in the scene as it is now: the scene is saved before and restored after every trial
    (pybullet ``saveState`` / ``restoreState``), so every outcome is one of the same pile. The scene is left
    as it was."""
    cid = scene.client
    outcomes = []
    for i in range(len(grasps)):
        state = p.saveState(physicsClientId=cid)
        try:
            outcomes.append(attempt_grasp(scene, grasps[i], cfg, remove_held=False)[0])
        finally:
            p.restoreState(stateId=state, physicsClientId=cid)
            p.removeState(state, physicsClientId=cid)
    return outcomes


def open_round(
    objects: ObjectSet, cfg: ClearingConfig, seed: int, index: int
) -> tuple[SimScene, np.random.Generator, np.random.Generator]:
    """Round ``index``'s settled scene (the caller closes it) and its view and policy random streams: a
    function of (seed, index) only (``SeedSequence([seed, index])``)."""
    rng_scene, rng_view, rng_policy = (
        np.random.default_rng(s) for s in np.random.SeedSequence([seed, index]).spawn(3)
    )
    sim = cfg.round_sim()
    scene = build_scene(objects, sim.scene, rng_scene, egl=sim.camera.renderer != "tiny")
    return scene, rng_view, rng_policy


def run_round(
    policy: GraspPolicy, objects: ObjectSet, cfg: ClearingConfig, seed: int, index: int, record: bool = False
) -> dict[str, Any]:
    """One clearing round (see the module docstring); returns its record (and ``frames`` when ``record``)."""
    from .camera import quiet_stdout

    sim = cfg.round_sim()
    scene, rng_view, rng_policy = open_round(objects, cfg, seed, index)
    t0 = time.perf_counter()
    try:
        K = intrinsics(sim.camera)
        names = lambda idx: objects.objects[idx].name  # noqa: E731
        placed = [names(i) for i in scene.object_index]
        attempts: list[dict[str, Any]] = []
        frames: list[np.ndarray] = []
        escaped: list[str] = []
        failures, end = 0, "cleared"
        while scene.bodies:
            if failures >= cfg.max_consecutive_failures:
                end = "failures"
                break
            if len(attempts) >= cfg.max_attempts:
                end = "max_attempts"
                break
            cam_pose, pts, normals, ids = observe(scene, sim, K, rng_view, scene.egl)
            grasp = policy.propose(Observation(pts, normals, ids, cam_pose, scene), rng_policy)
            if grasp is None:
                end = "no_proposal"
                break
            near = object_under(pts, ids, grasp.contacts[0])
            target = names(scene.object_index[near]) if near >= 0 else "floor"
            outcome, obj, frame, hit = attempt_grasp(scene, grasp, cfg, record)
            if frame is not None:
                frames.append(frame)
            attempts.append(
                {
                    "outcome": outcome,
                    "object": None if obj is None else names(obj),
                    "target": target,
                    "hit": [names(i) if i >= 0 else "floor" for i in hit],
                    "score": float(grasp.scores[0]),
                    "certainty": _float_or_none(grasp.certainty[0]),
                    "contact": [round(float(v), 5) for v in grasp.contacts[0]],
                    "width": float(grasp.widths[0]),
                }
            )
            failures = 0 if outcome == "held" else failures + 1
            settle(scene)
            escaped += [names(i) for i in remove_escaped(scene)]
        cleared = sum(a["outcome"] == "held" for a in attempts)
        rec = {
            "index": index,
            "placed": placed,
            "num_placed": len(placed),
            "cleared": cleared,
            "attempts": attempts,
            "num_attempts": len(attempts),
            "escaped": escaped,
            "left": len(scene.bodies),
            "end": end,
            "seconds": round(time.perf_counter() - t0, 2),
        }
        if record:
            rec["frames"] = frames
        return rec
    finally:
        with quiet_stdout():
            scene.close()


def _float_or_none(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None


def run_clearing(
    policy: GraspPolicy,
    objects: ObjectSet,
    cfg: ClearingConfig,
    rounds: int,
    seed: int = 0,
    record_round: int | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """``rounds`` rounds -> pooled ``success_rate``, ``clearing_rate`` (None when undefined) and every round.

    ``record_round``: also return that round's RGB frames under ``frames``.
    """
    t0 = time.perf_counter()
    recs = []
    frames: list[np.ndarray] = []
    for r in range(rounds):
        rec = run_round(policy, objects, cfg, seed, r, record=r == record_round)
        frames = rec.pop("frames", frames)
        recs.append(rec)
        if progress:
            print(
                f"  round {r}: cleared {rec['cleared']}/{rec['num_placed']} in {rec['num_attempts']} "
                "attempts "
                f"({rec['end']}, {rec['seconds']:.1f} s)",
                flush=True,
            )
    attempts = sum(r["num_attempts"] for r in recs)
    successes = sum(r["cleared"] for r in recs)
    placed = sum(r["num_placed"] for r in recs)
    outcomes = [a["outcome"] for r in recs for a in r["attempts"]]
    res = {
        "policy": policy.name,
        "objects": objects.name,
        "layout": cfg.sim.scene.layout,
        "rounds": rounds,
        "seed": seed,
        "attempts": attempts,
        "successes": successes,
        "placed": placed,
        "cleared": successes,
        "success_rate": successes / attempts if attempts else None,
        "clearing_rate": successes / placed if placed else None,
        "outcomes": {k: outcomes.count(k) for k in ("held", "dropped", "collision")},
        "config": {k: v for k, v in asdict(cfg).items() if k != "sim"},
        "sim": cfg.round_sim().to_dict(),
        "seconds": round(time.perf_counter() - t0, 1),
        "round_records": recs,
    }
    if record_round is not None:
        res["frames"] = frames
    return res


def save_frames(frames: list[np.ndarray], path: str, duration_ms: int = 700) -> str:
    """Write RGB frames ``(H, W, 3)`` as an animated ``.gif`` or a side-by-side ``.png`` strip
    (atomically)."""
    from pathlib import Path

    from PIL import Image

    out = Path(path)
    if out.suffix.lower() not in (".gif", ".png"):
        raise ValueError(f"frames are saved as .gif or .png, got {out}")
    if not frames:
        raise ValueError("no frames to save (the recorded round made no attempt)")
    images = [Image.fromarray(f) for f in frames]
    with atomic_path(out, suffix=out.suffix) as tmp:
        if out.suffix.lower() == ".gif":
            images[0].save(tmp, save_all=True, append_images=images[1:], duration=duration_ms, loop=0)
        else:
            strip = Image.new("RGB", (sum(i.width for i in images), max(i.height for i in images)), "white")
            x = 0
            for im in images:
                strip.paste(im, (x, 0))
                x += im.width
            strip.save(tmp)
    return str(out)
