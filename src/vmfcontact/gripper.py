"""The gripper: one frozen :class:`Gripper` (a parallel-jaw hand's dimensions and simulated closing) and
the Franka hand :data:`FRANKA`, the default. ``conf/gripper/<name>.yaml`` configures one
(``gripper=robotiq_2f85``); :func:`gripper_from_config` reads such a config, or a checkpoint's or a
dataset's record of it.

numpy only, so that light modules such as the scene file format can read it. Grasp poses built from it:
:mod:`vmfcontact.grasp`; the simulated hand: :mod:`vmfcontact.sim.gripper`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np

__all__ = ["Gripper", "FRANKA", "GripperError", "gripper_from_config", "load_gripper", "check_same_gripper"]

_TARGET = "vmfcontact.gripper.Gripper"


class GripperError(ValueError):
    """A gripper config that describes no usable hand, or two grippers that differ where they must agree."""


@dataclass(frozen=True)
class Gripper:
    """A parallel-jaw gripper (metres, newtons, m/s, kg; gripper frame x = closing direction, z = approach).

    Geometry (what the labels' collision check, the predictor's swept-hand filter, the pose convention and the
    pictures read):

    - ``depth``: hand origin to the fingers' contact line along z (the Contact-GraspNet convention): a grasp
      with contact c, baseline b, approach a and width w puts the hand origin at ``c + (w/2) b - depth a``.
    - ``max_width``: the largest opening (stored widths and the width head stay in (0, max_width]).
    - ``finger_joint_z``: z of the fingers' base (their prismatic joints in simulation); each finger's inner
      face (its pad) sits at x = +-opening/2.
    - each finger is a box ``finger_thickness`` thick along x (from its inner face outwards),
      ``2 finger_half_width`` wide along y, spanning z ``finger_z`` (the contact line ``depth`` lies inside);
    - the palm is a box ``2 palm_half_x`` x ``2 palm_half_y`` spanning z ``palm_z``.

    Simulation (:class:`vmfcontact.sim.gripper.SimHand`): ``palm_mesh`` / ``finger_mesh`` collision meshes
    (absolute, or relative to ``pybullet_data``; the finger mesh is the +x finger in its joint frame, the
    -x one is it turned by 180 degrees about z), or None for both: the boxes above. Each finger closes
    under position control with at most ``finger_force`` N at ``finger_speed`` m/s; ``palm_mass`` and
    ``finger_mass`` kg, ``friction`` (Coulomb, both pads).

    ``data_suffix`` is appended to the experiments' ``data/cache`` directory names, so that each gripper's
    labels live in their own folders (empty for the Franka hand, whose datasets predate the option).

    Franka values (:data:`FRANKA`), measured from pybullet_data's
    ``franka_panda/meshes/collision/{hand,finger}.obj`` (the meshes the simulated Franka hand collides
    with), axes mapped from that hand frame (x', y' = opening, z; same origin) by x = y', y = -x'; bounds
    rounded outwards to 0.1 mm:

    - finger.obj spans x' [-0.01048, 0.01049], y' [-0.00013, 0.02640], z [0.00013, 0.05385] in its link
      frame, which sits at z = ``finger_joint_z`` = 0.0584 with its inner face (y' = 0) at q = opening/2. So
      a finger is ``finger_thickness`` = 0.0265 thick along x (from its inner face outwards),
      ``finger_half_width`` = 0.0105 along y, and spans z ``finger_z`` = (0.0585, 0.1123); the contact
      line (z = ``depth`` = 0.1034) runs 9 mm below the fingertips. Near the tip the mesh pokes
      0.13 mm past the inner face into the opening: ignored, so that the faces sit at +-opening/2.
    - hand.obj spans x' [-0.03164, 0.03162], y' [-0.10399, 0.10043], z [-0.02592, 0.06596]: the palm is
      ``palm_half_x`` = 0.1040 along x (the larger side, made symmetric), ``palm_half_y`` = 0.0317 along
      y, and spans z ``palm_z`` = (-0.0260, 0.0660), overlapping the fingers' base.
    - ``max_width`` = 0.08: the simulated hand's fingers travel 0.04 m each.

    pybullet collides each mesh as its convex hull, whose bounding box these are: the boxes hold every
    point of the simulated hand (but that 0.13 mm sliver), and more. pybullet adds its own ~1 mm
    collision margin around the hulls.
    """

    name: str = "franka"
    depth: float = 0.1034
    max_width: float = 0.08
    finger_joint_z: float = 0.0584
    finger_thickness: float = 0.0265
    finger_half_width: float = 0.0105
    finger_z: tuple[float, float] = (0.0585, 0.1123)
    palm_half_x: float = 0.1040
    palm_half_y: float = 0.0317
    palm_z: tuple[float, float] = (-0.0260, 0.0660)
    palm_mesh: str | None = "franka_panda/meshes/collision/hand.obj"
    finger_mesh: str | None = "franka_panda/meshes/collision/finger.obj"
    finger_force: float = 40.0
    finger_speed: float = 0.1
    palm_mass: float = 0.81
    finger_mass: float = 0.1
    friction: float = 1.0
    data_suffix: str = ""

    def __post_init__(self) -> None:
        for key in ("finger_z", "palm_z"):  # YAML gives lists
            value = getattr(self, key)
            if not isinstance(value, (tuple, list)) or len(value) != 2:
                raise GripperError(
                    f"gripper {self.name}: {key} must be a pair (low, high) in m, got {value!r}"
                )
            object.__setattr__(self, key, (float(value[0]), float(value[1])))
        positive = (
            "depth max_width finger_thickness finger_half_width palm_half_x palm_half_y "
            "finger_force finger_speed palm_mass finger_mass"
        ).split()
        for key in positive:
            value = getattr(self, key)
            if (
                isinstance(value, bool)
                or not isinstance(value, (int, float))
                or not math.isfinite(value)
                or value <= 0
            ):
                raise GripperError(f"gripper {self.name}: {key} must be a finite number > 0, got {value!r}")
            object.__setattr__(self, key, float(value))
        if not math.isfinite(self.friction) or self.friction < 0:
            raise GripperError(f"gripper {self.name}: friction must be >= 0, got {self.friction!r}")
        (z0, z1), (p0, p1) = self.finger_z, self.palm_z
        if not z0 < self.depth < z1:
            raise GripperError(
                f"gripper {self.name}: the contact line (depth {self.depth} m) must lie on the fingers, "
                f"inside finger_z {self.finger_z}"
            )
        if not p0 < p1 or p1 < z0 - 1e-3:
            raise GripperError(
                f"gripper {self.name}: palm_z {self.palm_z} must be increasing and reach the fingers' base "
                f"(finger_z starts at {z0} m)"
            )
        if abs(self.finger_joint_z - z0) > 0.01:
            raise GripperError(
                f"gripper {self.name}: finger_joint_z ({self.finger_joint_z} m) must sit at the fingers' "
                f"base (finger_z starts at {z0} m)"
            )
        if (self.palm_mesh is None) != (self.finger_mesh is None):
            raise GripperError(
                f"gripper {self.name}: give both palm_mesh and finger_mesh, or neither (boxes)"
            )

    def to_dict(self) -> dict[str, Any]:
        """Plain data (JSON-able; tuples as lists), with ``_target_`` so that Hydra can build it again."""
        d = {"_target_": _TARGET, **asdict(self)}
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}

    def geometry(self) -> dict[str, Any]:
        """The fields that define grasps and collisions: the dimensions and collision meshes (not the name,
        the simulated closing and dynamics, or the data folders)."""
        skip = {
            "_target_",
            "name",
            "data_suffix",
            "finger_force",
            "finger_speed",
            "palm_mass",
            "finger_mass",
            "friction",
        }
        return {k: v for k, v in self.to_dict().items() if k not in skip}

    def pregrasp_opening(self, widths: Any, clearance: float | None = None) -> np.ndarray:
        """The opening (m) the hand takes on its way in to grasps of ``widths`` m (any shape): the full
        ``max_width`` when ``clearance`` is None (the VGN protocol and the clearing default),
        else ``widths + clearance``, at most ``max_width``. Same shape as ``widths``, float64."""
        w = np.asarray(widths, dtype=np.float64)
        if clearance is None:
            return np.full_like(w, self.max_width)
        if not np.isfinite(clearance) or clearance < 0:
            raise ValueError(f"pregrasp_clearance must be a finite number >= 0 m or None, got {clearance!r}")
        return np.minimum(w + float(clearance), self.max_width)

    def boxes(
        self, openings: np.ndarray, clearance: float = 0.0, margin: float = 0.0
    ) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper corners, each ``(G, 3, 3)`` float64 (grasp, box, axis), of the swept boxes.

        openings ``(G,)`` m (clipped to ``[0, max_width]``). Box 0: the +x finger, box 1: the -x finger,
        box 2: the palm; z ranges extended by ``clearance`` m towards -z, all sides grown by ``margin`` m.
        A point is inside box k when ``lo[k] <= x <= hi[k]`` on every axis.
        """
        half = np.clip(np.asarray(openings, dtype=np.float64), 0.0, self.max_width) / 2
        g = len(half)
        lo, hi = np.empty((g, 3, 3)), np.empty((g, 3, 3))
        lo[:, 0, 0], hi[:, 0, 0] = half, half + self.finger_thickness
        lo[:, 1, 0], hi[:, 1, 0] = -half - self.finger_thickness, -half
        lo[:, :2, 1], hi[:, :2, 1] = -self.finger_half_width, self.finger_half_width
        lo[:, :2, 2], hi[:, :2, 2] = self.finger_z
        lo[:, 2] = -self.palm_half_x, -self.palm_half_y, self.palm_z[0]
        hi[:, 2] = self.palm_half_x, self.palm_half_y, self.palm_z[1]
        lo[:, :, 2] -= clearance
        return lo - margin, hi + margin


FRANKA = Gripper()

_FIELDS = {f.name for f in fields(Gripper)}


def gripper_from_config(cfg: Mapping[str, Any] | Gripper | None, source: str = "gripper") -> Gripper:
    """The :class:`Gripper` a config describes: a ``conf/gripper/<name>.yaml`` mapping (its ``_target_``,
    if present, must be this class), a stored record of one (:meth:`Gripper.to_dict`), a ``Gripper``, or
    None (a checkpoint or dataset from before grippers were configurable: the Franka hand).

    Raises :class:`GripperError` naming ``source`` and the key on an unknown key or a bad value.
    """
    if cfg is None:
        return FRANKA
    if isinstance(cfg, Gripper):
        return cfg
    if not isinstance(cfg, Mapping):
        raise GripperError(f"{source}: expected a mapping of gripper dimensions, got {type(cfg).__name__}")
    d = dict(cfg)
    target = d.pop("_target_", _TARGET)
    if target != _TARGET:
        raise GripperError(f"{source}: _target_ must be {_TARGET}, got {target!r}")
    unknown = sorted(set(d) - _FIELDS)
    if unknown:
        raise GripperError(f"{source}: unknown key(s) {unknown}; allowed: {sorted(_FIELDS)}")
    try:
        return Gripper(**d)
    except GripperError as e:
        raise GripperError(f"{source}: {e}") from e


def load_gripper(name: str) -> Gripper:
    """A gripper by name (``conf/gripper/<name>.yaml``, e.g. ``robotiq_2f85``) or a path to such a YAML file
    (a user's own hand). Raises :class:`GripperError` naming the choices when there is none."""
    from pathlib import Path

    from omegaconf import OmegaConf

    from vmfcontact import CONF_DIR

    path = Path(name) if str(name).endswith((".yaml", ".yml")) else Path(CONF_DIR, "gripper", f"{name}.yaml")
    if not path.is_file():
        known = sorted(p.stem for p in Path(CONF_DIR, "gripper").glob("*.yaml"))
        raise GripperError(f"gripper={name}: no such gripper (known: {known}, or a path to a .yaml file)")
    try:
        cfg = OmegaConf.to_container(OmegaConf.load(path), resolve=True)
    except Exception as e:  # a YAML syntax error or an interpolation
        raise GripperError(f"gripper={name}: cannot read {path}: {e}") from e
    return gripper_from_config(cfg, str(path))


def check_same_gripper(
    trained: Gripper, used: Gripper, what: str, override: bool = False, hint: str | None = None
) -> None:
    """Raise :class:`GripperError` when ``used`` is not the gripper a model or dataset was made for
    (``trained``; name or geometry differ), unless ``override``. ``what`` names the model or dataset;
    ``hint`` ends the message (default: retrain, or ``override_gripper=true``)."""
    if override or (trained.name == used.name and trained.geometry() == used.geometry()):
        return
    a, b = trained.geometry(), used.geometry()
    diff = [k for k in a if a[k] != b[k]]
    detail = f" (they differ in {', '.join(diff)})" if diff else ""
    hint = hint or (
        f"retrain for {used.name!r} (python -m vmfcontact.train gripper={used.name} ...), or pass "
        "override_gripper=true to use it anyway"
    )
    raise GripperError(f"{what} was made for gripper {trained.name!r}, not {used.name!r}{detail}; {hint}")
