"""Object sets: named lists of meshes with scales, built from pybullet_data or from a directory.

A set config (``conf/objects/<name>.yaml``) has one of two forms::

    name: everyday            # source: items -- explicit meshes
    source: items
    items:
      - {name: duck, mesh: pybullet_data://duck_vhacd.obj, scale: 0.04}

    name: pile_train          # source: dir -- every URDF (or, when there is none, every OBJ) in a folder
    source: dir
    path: ../shared/objects/pile/train
    scale: 1.0                # multiplies the URDF's own mesh scale
    start: 0                  # optional slice of the sorted file list (a split)
    stop: null

``pybullet_data://`` paths resolve inside the installed pybullet_data package. Meshes with bad geometry
are rejected with the file named: an error for explicit items, a warning (and the object skipped) in a
directory, where one bad file among hundreds should not stop a run.
"""

from __future__ import annotations

import logging
import os
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .mesh import Mesh, MeshError, load_mesh

log = logging.getLogger(__name__)

PYBULLET_DATA = "pybullet_data://"


def resolve_path(path: str) -> Path:
    """Expand ``pybullet_data://`` and ``~`` in a path."""
    if path.startswith(PYBULLET_DATA):
        import pybullet_data

        return Path(pybullet_data.getDataPath()) / path[len(PYBULLET_DATA) :]
    return Path(os.path.expanduser(path))


@dataclass(frozen=True)
class ObjectSpec:
    """One object: a name, its mesh file (OBJ), a scale (scalar or per axis) and a mass in kg."""

    name: str
    mesh: str
    scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    mass: float = 0.1
    friction: float = 1.0


@dataclass
class ObjectSet:
    """A named set of objects with their loaded meshes (``meshes[i]`` belongs to ``objects[i]``)."""

    name: str
    objects: list[ObjectSpec]
    meshes: list[Mesh] = field(default_factory=list, repr=False)
    rejected: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.objects)


def _scale3(scale: Any) -> tuple[float, float, float]:
    s = np.broadcast_to(np.asarray(scale, dtype=float), (3,))
    return (float(s[0]), float(s[1]), float(s[2]))


def spec_from_urdf(urdf: str | os.PathLike, scale: float = 1.0) -> ObjectSpec:
    """Read the first link's collision mesh (else visual mesh), its scale and mass from a URDF."""
    urdf = Path(urdf)
    try:
        root = ET.parse(urdf).getroot()
    except (ET.ParseError, OSError) as e:
        raise MeshError(f"{urdf}: cannot parse URDF ({e})") from e
    mesh_el = root.find(".//collision/geometry/mesh")
    if mesh_el is None:
        mesh_el = root.find(".//visual/geometry/mesh")
    if mesh_el is None or not mesh_el.get("filename"):
        raise MeshError(f"{urdf}: URDF has no mesh geometry")
    fname = mesh_el.get("filename").replace("package://", "")
    mass_el = root.find(".//inertial/mass")
    try:
        own = [float(x) for x in mesh_el.get("scale", "1 1 1").split()]
        mass = float(mass_el.get("value", 0.1)) if mass_el is not None else 0.1
    except ValueError as e:
        raise MeshError(f"{urdf}: bad number in the URDF's mesh scale or inertial mass ({e})") from e
    mass = float(np.clip(mass, 0.02, 1.0)) if np.isfinite(mass) else 0.1
    return ObjectSpec(
        name=root.get("name", urdf.stem),
        mesh=str(urdf.parent / fname),
        scale=_scale3(np.asarray(_scale3(own)) * scale),
        mass=mass,
    )


def _dir_specs(path: Path, scale: float, start: int | None, stop: int | None) -> list[ObjectSpec | str]:
    if not path.is_dir():
        raise FileNotFoundError(f"object directory {path} does not exist")
    urdfs = sorted(path.rglob("*.urdf"))
    files = urdfs or sorted(f for f in path.rglob("*.obj") if "_visual" not in f.stem)
    if not files:
        raise FileNotFoundError(f"object directory {path} has no .urdf or .obj files")
    out: list[ObjectSpec | str] = []
    for f in files[start:stop]:
        if f.suffix == ".urdf":
            try:
                out.append(spec_from_urdf(f, scale))
            except MeshError as e:
                out.append(str(e))
        else:
            out.append(ObjectSpec(name=f.stem, mesh=str(f), scale=_scale3(scale)))
    return out


_SET_KEYS = {"name", "source", "items", "path", "scale", "start", "stop", "description"}
_ITEM_KEYS = {"name", "mesh", "scale", "mass", "friction"}


def load_object_set(cfg: Mapping[str, Any]) -> ObjectSet:
    """Build an ``ObjectSet`` from a set config (see module docstring) and load and validate its meshes."""
    cfg = dict(cfg)
    unknown = set(cfg) - _SET_KEYS
    if unknown:
        raise ValueError(
            f"object set config: unknown option(s) {sorted(unknown)}; allowed {sorted(_SET_KEYS)}"
        )
    source = cfg.get("source", "items")
    name = str(cfg.get("name", "objects"))
    specs: list[ObjectSpec | str]
    if source == "items":
        specs = []
        for it in cfg.get("items") or []:
            it = dict(it)
            bad = set(it) - _ITEM_KEYS
            if bad:
                raise ValueError(f"object set {name!r}: unknown item option(s) {sorted(bad)}")
            specs.append(
                ObjectSpec(
                    name=str(it["name"]),
                    mesh=str(resolve_path(str(it["mesh"]))),
                    scale=_scale3(it.get("scale", 1.0)),
                    mass=float(it.get("mass", 0.1)),
                    friction=float(it.get("friction", 1.0)),
                )
            )
    elif source == "dir":
        specs = _dir_specs(
            resolve_path(str(cfg["path"])), float(cfg.get("scale", 1.0)), cfg.get("start"), cfg.get("stop")
        )
    else:
        raise ValueError(f"object set {name!r}: unknown source {source!r} (use 'items' or 'dir')")

    objs, meshes, rejected = [], [], []
    for s in specs:
        if isinstance(s, str):
            rejected.append(s)
            continue
        try:
            meshes.append(load_mesh(s.mesh, s.scale))
            objs.append(s)
        except MeshError as e:
            if source == "items":
                raise
            rejected.append(str(e))
    for r in rejected:
        log.warning("object set %s: rejected %s", name, r)
    if not objs:
        raise ValueError(f"object set {name!r} has no usable objects ({len(rejected)} rejected)")
    return ObjectSet(name, objs, meshes, rejected)
