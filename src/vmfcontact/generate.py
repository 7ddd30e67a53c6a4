"""Generate simulated training data (Hydra CLI; config ``conf/generate.yaml``).

    python -m vmfcontact.generate out_dir=DIR num_scenes=N objects=SET seed=S workers=W [gripper=NAME]
    python -m vmfcontact.generate validate=DIR

Scene i of a dataset depends only on (seed, i), whatever the number of workers. A rerun resumes: scenes
whose files are all present and valid are skipped, a corrupt file is reported and its scene regenerated.
``DIR/dataset.json`` records the configuration the files were made with; a run whose objects, simulation
settings or gripper differ from a folder's is refused (GenerateError naming the first difference), so one
folder never mixes scenes made two ways.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from . import CONF_DIR
from .cli import check_writable_dir
from .data.scene import SceneFileError, load_scene, save_scene, scene_filename
from .gripper import GripperError, check_same_gripper, gripper_from_config
from .io import atomic_write_json

_TOP_KEYS = {
    "objects",
    "out_dir",
    "num_scenes",
    "start_index",
    "seed",
    "workers",
    "validate",
    "compress",
    "progress",
    "sim",
    "gripper",
}

# --- worker side -------------------------------------------------------------------------------------

_STATE: dict[str, Any] = {}


def _init_worker(
    objects_cfg: dict, sim_cfg: dict, out_dir: str, seed: int, compress: bool, gripper_cfg: dict | None = None
) -> None:
    import logging

    from .sim.objects import load_object_set
    from .sim.pipeline import GenConfig

    logging.getLogger("vmfcontact.sim.objects").setLevel(logging.ERROR)  # the parent already warned
    import open3d  # noqa: F401  - imported once here (~1 s) rather than inside the first scene's timing

    _STATE.update(
        objects=load_object_set(objects_cfg),
        cfg=GenConfig.from_dict(sim_cfg),
        out_dir=Path(out_dir),
        seed=seed,
        compress=compress,
        gripper=gripper_from_config(gripper_cfg),
    )


def _make_scene(index: int) -> dict[str, Any]:
    """Generate and save one scene; returns its statistics."""
    from .sim.pipeline import generate_scene

    t0 = time.perf_counter()
    timings: dict[str, float] = {}
    views = generate_scene(
        _STATE["objects"], _STATE["cfg"], _STATE["seed"], index, timings, _STATE["gripper"]
    )
    t1 = time.perf_counter()
    for v, data in enumerate(views):
        save_scene(_STATE["out_dir"] / scene_filename(index, v), data, compress=_STATE["compress"])
    timings["writing"] = time.perf_counter() - t1
    return {
        "index": index,
        "views": len(views),
        "points": int(np.mean([len(d.points) for d in views])),
        "grasps": len(views[0].grasp_widths),
        "objects": len(views[0].object_poses),
        "seconds": time.perf_counter() - t0,
        "timings": timings,
    }


# --- parent side ------------------------------------------------------------------------------------


def scene_status(out_dir: Path, index: int, num_views: int, seed: int | None = None) -> tuple[str, str]:
    """``("ok" | "missing" | "corrupt", reason)`` for the files of one scene."""
    for v in range(num_views):
        path = out_dir / scene_filename(index, v)
        if not path.exists():
            return "missing", str(path)
        try:
            d = load_scene(path)
        except SceneFileError as e:
            return "corrupt", str(e)
        if d.meta.get("scene_index") != index or (seed is not None and d.meta.get("seed") != seed):
            return (
                "corrupt",
                f"{path}: metadata says seed {d.meta.get('seed')}, scene {d.meta.get('scene_index')}",
            )
    return "ok", ""


def _first_difference(a: Any, b: Any, key: str) -> str | None:
    """The first dotted key where JSON values ``a`` and ``b`` differ, as ``"key=a (now b)"``; None: equal."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b), key=lambda k: (k != "name", k)):  # a set's name first
            why = _first_difference(a.get(k), b.get(k), f"{key}.{k}")
            if why:
                return why
        return None
    short = lambda v: r if len(r := repr(v)) <= 60 else r[:57] + "..."  # noqa: E731
    return None if a == b else f"{key}={short(a)} (now {short(b)})"


def manifest_difference(manifest: dict[str, Any], objects: dict[str, Any], sim: Any) -> str | None:
    """How a dataset's ``dataset.json`` differs from the objects and simulation settings (a ``GenConfig``)
    a run would make scenes with now, e.g. ``"sim.labels.collision_margin=0.004 (now 0.002)"``; None when
    they agree. Keys a manifest predates take their defaults; the mesh folder's path is not compared (the
    same set may be read from another place)."""
    from .sim.pipeline import GenConfig

    try:
        stored = GenConfig.from_dict(manifest.get("sim") or {}).to_dict()
    except (TypeError, ValueError) as e:
        return f"sim settings this version cannot read ({e})"
    plain = lambda d: json.loads(json.dumps(d))  # noqa: E731  - tuples as lists, as stored
    why = _first_difference(plain(stored), plain(sim.to_dict()), "sim")
    if why:
        return why
    if isinstance(manifest.get("objects"), dict) and isinstance(objects, dict):
        drop = lambda d: {k: v for k, v in plain(d).items() if k not in ("path", "description")}  # noqa: E731
        return _first_difference(drop(manifest["objects"]), drop(objects), "objects")
    return None


class GenerateError(ValueError):
    """An option, input or output directory the generator cannot use; the message names the key or file."""


def read_manifest(path: Path) -> dict[str, Any]:
    """A dataset's ``dataset.json``; a ``GenerateError`` naming the file when it is unreadable."""
    try:
        m = json.loads(path.read_text())
        if not isinstance(m, dict):
            raise ValueError(f"a {type(m).__name__}, not an object")
        if "seed" in m and "sim" in m and "start_index" in m and "num_scenes" in m:
            return m
        raise ValueError("keys seed/start_index/num_scenes/sim missing")
    except (ValueError, OSError) as e:  # JSONDecodeError is a ValueError
        raise GenerateError(
            f"{path} is corrupt ({e}); delete it (the scene files are kept and re-checked)"
        ) from e


def _int_option(cfg: dict[str, Any], key: str, minimum: int) -> int:
    v = cfg[key]
    if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
        raise GenerateError(f"{key} must be an integer >= {minimum}, got {v!r}")
    return v


def validate_dir(directory: str | os.PathLike) -> int:
    """Check every scene file in a directory (and completeness against ``dataset.json``); prints a report,
    returns the number of problems. A missing directory or one without scene files raises ``GenerateError``;
    a view with no points counts as invalid."""
    directory = Path(directory)
    if not directory.is_dir():
        raise GenerateError(f"validate={directory}: no such directory")
    files = sorted(directory.glob("scene_*.npz"))
    manifest = directory / "dataset.json"
    if not files and not manifest.exists():
        raise GenerateError(f"validate={directory}: no scene files (scene_*.npz) and no dataset.json")
    bad, grasps, points = [], [], []
    for f in files:
        try:
            d = load_scene(f)
            if len(d.points) == 0:
                raise SceneFileError(f"{f}: the view has no points")
            grasps.append(len(d.grasp_widths))
            points.append(len(d.points))
        except SceneFileError as e:
            bad.append(str(e))
    missing: list[str] = []
    if manifest.exists():
        m = read_manifest(manifest)
        for i in range(m["start_index"], m["start_index"] + m["num_scenes"]):
            for v in range(m["sim"]["num_views"]):
                if not (directory / scene_filename(i, v)).exists():
                    missing.append(scene_filename(i, v))
    for b in bad:
        print(f"INVALID {b}")
    if missing:
        print(
            f"MISSING {len(missing)} file(s): {', '.join(missing[:10])}{' ...' if len(missing) > 10 else ''}"
        )
    print(
        f"validated {len(files)} file(s) in {directory}: {len(files) - len(bad)} valid, {len(bad)} invalid, "
        f"{len(missing)} missing; mean points {np.mean(points) if points else 0:.0f}, "
        f"mean grasps {np.mean(grasps) if grasps else 0:.0f}"
    )
    return len(bad) + len(missing)


def run(cfg: dict[str, Any]) -> dict[str, Any]:
    """Generate (or resume) a dataset from a resolved config dict; returns the summary."""
    from .sim.objects import load_object_set
    from .sim.pipeline import GenConfig

    unknown = set(cfg) - _TOP_KEYS
    if unknown:
        raise GenerateError(f"unknown option(s) {sorted(unknown)}; allowed: {sorted(_TOP_KEYS)}")
    for key, minimum in (("num_scenes", 1), ("start_index", 0), ("seed", 0), ("workers", 1)):
        _int_option(cfg, key, minimum)
    if not cfg.get("out_dir"):
        raise GenerateError("out_dir is not set (out_dir=DIR)")
    sim = GenConfig.from_dict(cfg["sim"])  # fails early, with a clear message, on unknown options
    out_dir = Path(cfg["out_dir"])
    check_writable_dir(out_dir, "out_dir", GenerateError)
    gripper = gripper_from_config(cfg.get("gripper"), "gripper")
    mpath = out_dir / "dataset.json"
    old = read_manifest(mpath) if mpath.exists() else None
    if old is not None:  # labels of one gripper per folder (a dataset from before the option: Franka)
        made_for = gripper_from_config(old.get("gripper"), f"{mpath} gripper")
        if any(out_dir.glob("scene_*.npz")):
            try:  # the labels depend on the hand's name and geometry, not on its simulated closing
                check_same_gripper(
                    made_for, gripper, f"{out_dir} (dataset.json)", hint="choose another out_dir"
                )
            except GripperError as e:
                raise GenerateError(str(e)) from e
    objects = load_object_set(cfg["objects"])
    for stale in out_dir.glob(".scene_*.tmp-*"):  # left by a killed run
        stale.unlink()
    seed, start, n = int(cfg["seed"]), int(cfg["start_index"]), int(cfg["num_scenes"])
    manifest = {
        "seed": seed,
        "start_index": start,
        "num_scenes": n,
        "objects": cfg["objects"],
        "sim": sim.to_dict(),
        "gripper": gripper.to_dict(),
        "rejected_meshes": objects.rejected,
    }
    if old is not None and any(out_dir.glob("scene_*.npz")):
        why = manifest_difference(old, cfg["objects"], sim)
        if why:
            raise GenerateError(
                f"{out_dir} holds scenes made with {why}: choose another out_dir, or delete its scene files "
                "to make them anew (nothing was changed)"
            )
        if old.get("seed") != seed:
            print(
                f"warning: {mpath} was written with seed {old.get('seed')}; files of another seed are "
                "regenerated",
                file=sys.stderr,
            )
    atomic_write_json(mpath, manifest, indent=1)

    todo, skipped, corrupt = [], 0, []
    for i in range(start, start + n):
        status, reason = scene_status(out_dir, i, sim.num_views, seed)
        if status == "ok":
            skipped += 1
        else:
            if status == "corrupt":
                corrupt.append(reason)
                print(f"corrupt, regenerating: {reason}", file=sys.stderr)
            todo.append(i)

    from tqdm import tqdm

    t0 = time.perf_counter()
    stats: list[dict[str, Any]] = []
    workers = max(1, int(cfg["workers"]))
    initargs = (cfg["objects"], cfg["sim"], str(out_dir), seed, bool(cfg["compress"]), gripper.to_dict())
    bar = tqdm(total=len(todo), desc="scenes", unit="scene", disable=not cfg["progress"] or not todo)
    if workers == 1 or len(todo) <= 1:
        _init_worker(*initargs)
        for i in todo:
            stats.append(_make_scene(i))
            bar.update()
    else:
        # one thread per worker (open3d's OpenMP, BLAS, llvmpipe for EGL would each take every core);
        # spawned workers read the environment at start
        saved = dict(os.environ)
        for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "LP_NUM_THREADS"):
            os.environ.setdefault(var, "1")
        try:
            with mp.get_context("spawn").Pool(workers, initializer=_init_worker, initargs=initargs) as pool:
                for s in pool.imap_unordered(_make_scene, todo):
                    stats.append(s)
                    bar.update()
        finally:
            os.environ.clear()
            os.environ.update(saved)
    bar.close()
    wall = time.perf_counter() - t0
    stage = {
        k: float(sum(s["timings"].get(k, 0.0) for s in stats))
        for k in ("physics", "rendering", "labelling", "writing")
    }
    summary = {
        "out_dir": str(out_dir),
        "generated": len(stats),
        "skipped_valid": skipped,
        "regenerated_corrupt": len(corrupt),
        "views": sum(s["views"] for s in stats),
        "mean_objects": float(np.mean([s["objects"] for s in stats])) if stats else 0.0,
        "mean_points": float(np.mean([s["points"] for s in stats])) if stats else 0.0,
        "mean_grasps_per_scene": float(np.mean([s["grasps"] for s in stats])) if stats else 0.0,
        "seconds": wall,
        "scenes_per_minute": 60 * len(stats) / wall if stats and wall > 0 else 0.0,
        "stage_seconds": stage,
        "workers": workers,
    }
    print(
        f"done: {summary['generated']} scene(s) generated ({summary['regenerated_corrupt']} were corrupt), "
        f"{skipped} already valid; {summary['views']} view(s); "
        f"per scene: {summary['mean_objects']:.1f} objects, "
        f"{summary['mean_points']:.0f} points, {summary['mean_grasps_per_scene']:.0f} grasps; "
        f"{wall:.1f} s ({summary['scenes_per_minute']:.1f} scenes/min, {workers} worker(s)); stage seconds "
        + ", ".join(f"{k} {v:.1f}" for k, v in stage.items())
    )
    return summary


def main() -> None:
    """Hydra entry point."""
    import hydra
    from omegaconf import DictConfig, OmegaConf

    @hydra.main(config_path=CONF_DIR, config_name="generate", version_base="1.3")
    def _main(cfg: DictConfig) -> None:
        # expected failures (bad options, no usable objects, unwritable out_dir, corrupt dataset.json, a
        # simulator error) end in one line and exit status 1, not a traceback
        try:
            if cfg.get("validate") is not None:
                if not str(cfg.validate).strip():
                    raise GenerateError("validate= needs a directory (validate=DIR)")
                sys.exit(1 if validate_dir(cfg.validate) else 0)
            run(OmegaConf.to_container(cfg, resolve=True, throw_on_missing=True))
        except (
            OSError,
            ValueError,
            RuntimeError,
        ) as e:  # GenerateError, MeshError, SceneFileError are ValueErrors
            sys.exit(f"[vmfcontact.generate] error: {e}")

    _main()


if __name__ == "__main__":
    main()
