"""Scene files -> training batches: dataset, collation of ragged grasps, and the Lightning DataModule.

Splits are by *scene* (all views of a scene land in the same split), chosen by a seeded permutation of
the scene indices, so they do not change when more views are added. Out-of-distribution test scenes come
from a separate directory (another object set).

Each item is one view: ``num_points`` points sampled from the cloud (without replacement when it has
enough, with replacement otherwise), centred on the cloud's mean (``center`` is returned to undo it),
optionally rotated about the vertical (world z) and jittered; with ``min_height`` only points higher than
that above the table (world z = 0; the generator corrects each view's depth scale from the table plane)
are sampled, so the contact candidates land on objects and not on the ~75% of the view that is table;
``point_object_ids`` (-1: background)
come along. Ground-truth surfaces are subsampled to
``num_gt_points``. Grasps are padded per batch with a mask.

Reproducibility. With ``sample_seed`` set, every random choice of an item (point subset, rotation, jitter)
is drawn from ``(sample_seed, epoch, index)`` alone, and the training order of epoch ``e`` is a permutation
drawn from ``(sample_seed, e)`` (:class:`ResumableSampler`), which starts at the trainer's global step: a
run resumed from a checkpoint sees exactly the batches an uninterrupted run would, with any number of
workers. Evaluation items use ``(sample_seed, index)``: the same points every epoch.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from torch import Tensor
from torch.utils.data import DataLoader, Dataset, DistributedSampler

from vmfcontact.data.scene import SceneData, SceneFileError, load_scene
from vmfcontact.gripper import FRANKA, Gripper, check_same_gripper, gripper_from_config

# what to do when a dataset was labelled for another gripper
_OTHER_DATA = (
    "generate data for this gripper into another folder (python -m vmfcontact.generate gripper=NAME "
    "out_dir=DIR) and point data.data_dir / data.ood_dir at it"
)

__all__ = [
    "SceneDataset",
    "SceneDataModule",
    "ResumableSampler",
    "collate_scenes",
    "scene_files",
    "ensure_dataset",
    "sim_settings",
    "check_generate_config",
    "check_scene_files",
]

GRASP_KEYS = ("grasp_contacts", "grasp_baselines", "grasp_approaches", "grasp_widths")


def scene_files(directory: str | Path) -> list[Path]:
    """Sorted scene files (``scene_*.npz``) of a directory; a clear error when there are none."""
    d = Path(directory)
    if not d.is_dir():
        raise FileNotFoundError(
            f"scene directory {d} does not exist (generate one: python -m vmfcontact.generate out_dir={d})"
        )
    files = sorted(d.glob("scene_*.npz"))
    for f in [f for f in files if not _is_scene_name(f)]:
        print(
            f"[vmfcontact] warning: ignoring {f}: not a scene file name (scene_<index>_v<view>.npz)",
            file=sys.stderr,
        )
    files = [f for f in files if _is_scene_name(f)]
    if not files:
        raise FileNotFoundError(f"no scene files (scene_*.npz) in {d}")
    return files


def _scene_index(path: Path) -> int:
    return int(path.stem.split("_")[1])


def _is_scene_name(path: Path) -> bool:
    """``scene_<digits>[_v<digits>].npz`` (not e.g. ``scene_copy.npz``)."""
    parts = path.stem.split("_")
    return (
        len(parts) in (2, 3)
        and parts[1].isdigit()
        and (len(parts) == 2 or (parts[2][:1] == "v" and parts[2][1:].isdigit()))
    )


def check_scene_files(
    files: Sequence[Path], on_error: str = "raise", gripper: Gripper | None = None
) -> tuple[list[Path], list[str]]:
    """Load every file once (validated) before training; returns (good files, problems).

    ``on_error``: ``raise`` (a ``SceneFileError`` naming the first bad file and how many are bad) or ``skip``
    (a warning naming each bad file; the rest are kept). ``gripper``: the files must be labelled for it
    (:class:`vmfcontact.gripper.GripperError` naming the file and both grippers otherwise, whatever
    ``on_error``).
    """
    good, bad = [], []
    for f in files:
        try:
            scene = load_scene(f)
            if len(scene.points) == 0:
                raise SceneFileError(f"{f}: the point cloud is empty")
            if gripper is not None:
                check_same_gripper(scene.gripper, gripper, f"scene file {f}", hint=_OTHER_DATA)
            good.append(f)
        except SceneFileError as e:
            bad.append(str(e))
    if bad and on_error == "raise":
        more = f" (and {len(bad) - 1} more bad file(s))" if len(bad) > 1 else ""
        raise SceneFileError(
            f"{bad[0]}{more}; regenerate (python -m vmfcontact.generate) or set data.on_bad_file=skip"
        )
    for b in bad:
        print(f"[vmfcontact] warning: skipping bad scene file: {b}", file=sys.stderr, flush=True)
    return good, bad


class ResumableSampler(DistributedSampler):
    """Training order: epoch ``e`` is the permutation of ``range(n)`` drawn from ``(seed, e)``; yields
    ``(index, epoch)`` keys for :class:`SceneDataset`.

    ``start_step`` (a callable, evaluated when an epoch's iterator is made; e.g. the trainer's global step)
    places the stream: step ``s`` is batch ``s % B`` of epoch ``s // B`` (``B`` batches of ``batch_size`` per
    epoch, the last one possibly short), so a resumed run continues mid-epoch where it stopped.

    Under DDP (``num_replicas`` ranks, this one ``rank``) each rank takes every ``num_replicas``-th entry of
    the permutation (padded by wrapping around to a multiple of ``num_replicas``, as ``DistributedSampler``
    does), and ``B`` counts this rank's batches: the same step places every rank in the same epoch. A
    ``DistributedSampler`` subclass so Lightning does not wrap it again (``set_epoch`` is not needed: the
    epoch follows from the step).
    """

    def __init__(
        self, n: int, batch_size: int, seed: int, start_step: Any = None, num_replicas: int = 1, rank: int = 0
    ) -> None:
        if not 0 <= rank < num_replicas:
            raise ValueError(f"rank {rank} outside 0..{num_replicas - 1}")
        self.n, self.batch_size, self.seed = int(n), int(batch_size), int(seed)
        self.num_replicas, self.rank = int(num_replicas), int(rank)
        self.shuffle, self.drop_last, self.epoch = True, False, 0  # DistributedSampler's attributes
        self.num_samples = math.ceil(self.n / self.num_replicas) if self.n else 0
        self.total_size = self.num_samples * self.num_replicas
        self.batches_per_epoch = max(1, math.ceil(self.num_samples / self.batch_size))
        self.start_step = start_step or (lambda: 0)

    def __len__(self) -> int:
        return self.num_samples

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch  # unused: the epoch is the step's

    def permutation(self, epoch: int) -> np.ndarray:
        """The order of epoch ``epoch`` ``(n,)`` (all ranks)."""
        return np.random.default_rng([self.seed, epoch]).permutation(self.n)

    def shard(self, epoch: int) -> np.ndarray:
        """This rank's part of epoch ``epoch``'s order ``(num_samples,)``."""
        perm = self.permutation(epoch)
        if self.num_replicas == 1:
            return perm
        perm = np.resize(perm, self.total_size)  # wraps around
        return perm[self.rank :: self.num_replicas]

    def __iter__(self):
        step = int(self.start_step())
        epoch, batch = divmod(step, self.batches_per_epoch)
        for i in self.shard(epoch)[batch * self.batch_size :]:
            yield (int(i), epoch)


GENERATE_KEYS = ("num_scenes", "objects", "seed", "ood_num_scenes", "ood_objects", "workers", "sim")


def sim_settings(option: str = "default") -> dict[str, Any]:
    """``conf/sim/<option>.yaml`` composed (its defaults list applied), as the generator's ``sim=<option>``
    gives it: a plain dict for :func:`ensure_dataset` or ``GenConfig.from_dict``."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from omegaconf import OmegaConf

    from vmfcontact import CONF_DIR

    if GlobalHydra.instance().is_initialized():  # inside a Hydra app (its search path has CONF_DIR)
        cfg = compose("generate", [f"sim={option}"])
    else:
        with initialize_config_dir(CONF_DIR, version_base="1.3"):
            cfg = compose("generate", [f"sim={option}"])
    return OmegaConf.to_container(cfg.sim, resolve=True)


def ensure_dataset(
    directory: str | Path,
    num_scenes: int,
    objects: str | Mapping[str, Any],
    seed: int,
    sim: str | Mapping[str, Any] | None = None,
    workers: int = 1,
    gripper: Gripper = FRANKA,
) -> Path:
    """Generate ``num_scenes`` scenes into ``directory`` (``vmfcontact.generate.run``) unless they exist
    (resumable). ``objects``: a set's name (``conf/objects/<name>.yaml``) or its config; ``sim``: an option of
    ``conf/sim`` (e.g. ``"small"``) or simulation settings as :func:`sim_settings` gives them (keys left out
    take the ``GenConfig`` defaults, which are ``conf/sim/default.yaml``'s); the grasps are labelled for
    ``gripper``. Existing scenes made with other objects or settings (their ``dataset.json``) are a
    ``ValueError`` naming the first difference: a run never trains on data its config does not describe."""
    from vmfcontact import CONF_DIR
    from vmfcontact.generate import manifest_difference, read_manifest, run
    from vmfcontact.sim.pipeline import GenConfig

    d = Path(directory)
    have = {_scene_index(p) for p in d.glob("scene_*.npz")} if d.is_dir() else set()
    if isinstance(objects, str):
        from omegaconf import OmegaConf

        name = objects
        objects = OmegaConf.to_container(
            OmegaConf.load(Path(CONF_DIR, "objects", f"{name}.yaml")), resolve=True
        )
    else:
        name = objects.get("name", "objects")
    if isinstance(sim, str):
        sim = sim_settings(sim)
    manifest = d / "dataset.json"
    if have and manifest.exists():
        why = manifest_difference(
            read_manifest(manifest), dict(objects), GenConfig.from_dict(dict(sim or {}))
        )
        if why:
            raise ValueError(
                f"{d} holds scenes made with {why}, unlike data.generate: choose another data_dir (or delete "
                "its scene files to make them anew)"
            )
    if len(have) >= num_scenes:
        return d
    print(f"[vmfcontact] generating {num_scenes} scenes of {name} into {d} (seed {seed})", flush=True)
    run(
        {
            "objects": dict(objects),
            "out_dir": str(d),
            "num_scenes": int(num_scenes),
            "start_index": 0,
            "seed": int(seed),
            "workers": int(workers),
            "validate": None,
            "compress": False,
            "progress": False,
            "sim": GenConfig.from_dict(dict(sim or {})).to_dict(),
            "gripper": gripper.to_dict(),
        }
    )
    return d


def check_generate_config(generate: Mapping[str, Any]) -> dict[str, Any]:
    """``data.generate`` checked before any work: known keys, the set names, the simulation settings
    (``GenConfig``); ``ValueError`` naming the key."""
    g = dict(generate)
    unknown = sorted(set(g) - set(GENERATE_KEYS))
    if unknown:
        raise ValueError(f"unknown option(s) data.generate.{unknown}; allowed: {list(GENERATE_KEYS)}")
    for key in ("num_scenes", "objects"):
        if g.get(key) is None:
            raise ValueError(f"data.generate.{key} is not set")
    from vmfcontact import CONF_DIR
    from vmfcontact.sim.pipeline import GenConfig

    for key in ("objects", "ood_objects"):
        v = g.get(key)
        if isinstance(v, str) and not Path(CONF_DIR, "objects", f"{v}.yaml").is_file():
            raise ValueError(f"data.generate.{key}={v}: no object set conf/objects/{v}.yaml")
    try:
        GenConfig.from_dict(dict(g.get("sim") or {}))
    except (TypeError, ValueError) as e:
        raise ValueError(str(e).replace("sim.", "data.generate.sim.", 1)) from e
    return g


def _world() -> tuple[int, int]:
    """(world size, rank) of the initialised process group; (1, 0) without one."""
    import torch.distributed as dist

    if dist.is_available() and dist.is_initialized():
        return dist.get_world_size(), dist.get_rank()
    return 1, 0


def _rotation_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], dtype=np.float32)


class SceneDataset(Dataset):
    """One item per scene file (view).

    Args:
        files: scene files. num_points: N points per cloud. num_gt_points: ground-truth surface samples.
        rotate: random rotation about the vertical. jitter: std (metres) of Gaussian point jitter, clipped at
        3 std.
        min_height: metres; sample only points above it (None: every point). A view with fewer than
        ``MIN_ABOVE`` such points (an empty table) falls back to every point.
        seed: None: item randomness follows torch's global RNG; else it is drawn from ``(seed, index)``, or
        ``(seed, epoch, index)`` for a key ``(index, epoch)`` (see :class:`ResumableSampler`).
        cache: keep each scene in memory after its first read (per process, so per DataLoader worker;
        about the files' size on disk): saves the read and validation of every later epoch (~9 ms a view).
    """

    MIN_ABOVE = 32
    # a view of an empty table (every object rolled out of the workspace) gets its ``num_gt_points`` surface
    # samples this far (m) below the cloud's centre: the batch keeps one shape, and no contact's
    # reconstruction patch (``data.targets.surface_patches``, a radius of centimetres) reaches them
    EMPTY_SURFACE = (0.0, 0.0, -10.0)

    def __init__(
        self,
        files: Sequence[str | Path],
        num_points: int = 20000,
        num_gt_points: int = 8192,
        rotate: bool = False,
        jitter: float = 0.0,
        min_height: float | None = None,
        seed: int | None = None,
        cache: bool = False,
    ) -> None:
        self.files = [Path(f) for f in files]
        self.num_points, self.num_gt_points = int(num_points), int(num_gt_points)
        self.rotate, self.jitter = bool(rotate), float(jitter)
        self.min_height = None if min_height is None else float(min_height)
        self.seed = None if seed is None else int(seed)
        self.cache: dict[int, SceneData] | None = {} if cache else None

    def __len__(self) -> int:
        return len(self.files)

    def _rng(self, key: int | tuple[int, int]) -> tuple[int, np.random.Generator]:
        if isinstance(key, tuple):
            i, epoch = int(key[0]), int(key[1])
            words = [epoch, i]
        else:
            i = int(key)
            words = [i]
        if self.seed is None:
            # follows torch/Lightning seeding
            return i, np.random.default_rng(int(torch.randint(0, 2**62, ()).item()))
        return i, np.random.default_rng([self.seed, *words])

    def __getitem__(self, key: int | tuple[int, int]) -> dict[str, Tensor]:
        """Item ``key`` (an index, or ``(index, epoch)``)."""
        i, rng = self._rng(key)
        path = self.files[i]
        scene = self.cache.get(i) if self.cache is not None else None
        if scene is None:
            scene = load_scene(path)
            if self.cache is not None:
                self.cache[i] = scene
        p = len(scene.points)
        if p == 0:
            raise SceneFileError(f"{path}: the point cloud is empty; cannot sample {self.num_points} points")
        pool = np.arange(p)
        if self.min_height is not None:
            above = np.flatnonzero(scene.points[:, 2] > self.min_height)
            pool = above if len(above) >= self.MIN_ABOVE else pool
        pick = rng.choice(pool, self.num_points, replace=len(pool) < self.num_points)
        pts, nrm, ids = scene.points[pick], scene.normals[pick], scene.point_object_ids[pick]
        center = pts.mean(0)
        gt = scene.gt_points
        if len(gt):
            gt = gt[rng.choice(len(gt), self.num_gt_points, replace=len(gt) < self.num_gt_points)]
        else:  # no object left on the table: no surface within any patch radius (all masked), same shape
            gt = np.broadcast_to(center + np.array(self.EMPTY_SURFACE), (self.num_gt_points, 3))
        rot = _rotation_z(rng.uniform(0, 2 * math.pi)) if self.rotate else np.eye(3, dtype=np.float32)

        def place(x: np.ndarray) -> np.ndarray:  # positions: centre, then rotate
            return ((x - center) @ rot.T).astype(np.float32)

        def turn(v: np.ndarray) -> np.ndarray:  # directions: rotate only
            return (v @ rot.T).astype(np.float32)

        pts = place(pts)
        if self.jitter > 0:
            pts = pts + np.clip(
                rng.normal(0, self.jitter, pts.shape), -3 * self.jitter, 3 * self.jitter
            ).astype(np.float32)
        return {
            "points": torch.from_numpy(pts),
            "normals": torch.from_numpy(turn(nrm)),
            "point_object_ids": torch.from_numpy(ids.astype(np.int64)),
            "gt_points": torch.from_numpy(place(gt)),
            "grasp_contacts": torch.from_numpy(place(scene.grasp_contacts)),
            "grasp_baselines": torch.from_numpy(turn(scene.grasp_baselines)),
            "grasp_approaches": torch.from_numpy(turn(scene.grasp_approaches)),
            "grasp_widths": torch.from_numpy(scene.grasp_widths.astype(np.float32)),
            "center": torch.from_numpy(center.astype(np.float32)),
            "rotation": torch.from_numpy(rot),
            "scene_index": torch.tensor(int(scene.meta.get("scene_index", -1))),
        }


def scene_loader(
    files: Sequence[str | Path],
    num_points: int,
    num_gt_points: int,
    batch_size: int,
    *,
    rotate: bool = False,
    jitter: float = 0.0,
    min_height: float | None = None,
    seed: int | None = None,
    cache: bool = False,
    num_workers: int = 0,
    shuffle: bool = False,
    sampler: Any = None,
) -> DataLoader:
    """A DataLoader of scene files (:class:`SceneDataset` batched by :func:`collate_scenes`): the one used for
    training, validation, testing (:class:`SceneDataModule`) and ``vmfcontact.evaluate``. The defaults are
    evaluation's: no rotation or jitter, in file order, in this process."""
    ds = SceneDataset(
        files,
        num_points,
        num_gt_points,
        rotate=rotate,
        jitter=jitter,
        min_height=min_height,
        seed=seed,
        cache=cache,
    )
    return DataLoader(
        ds,
        batch_size=batch_size,
        shuffle=shuffle,
        sampler=sampler,
        num_workers=num_workers,
        collate_fn=collate_scenes,
        drop_last=False,
        persistent_workers=num_workers > 0,
    )


def collate_scenes(items: list[dict[str, Tensor]]) -> dict[str, Tensor]:
    """Stack fixed-size fields; pad the ragged grasp arrays to the batch's largest G with ``grasp_mask``."""
    out = {
        k: torch.stack([it[k] for it in items])
        for k in ("points", "normals", "point_object_ids", "gt_points", "center", "rotation", "scene_index")
    }
    g = max(len(it["grasp_widths"]) for it in items)
    b = len(items)
    out["grasp_mask"] = torch.zeros(b, g, dtype=torch.bool)
    for k in GRASP_KEYS:
        shape = items[0][k].shape[1:]
        out[k] = torch.zeros((b, g, *shape), dtype=torch.float32)
    for i, it in enumerate(items):
        n = len(it["grasp_widths"])
        out["grasp_mask"][i, :n] = True
        for k in GRASP_KEYS:
            out[k][i, :n] = it[k]
    # padded baselines/approaches are unit too, so no NaN can arise from them
    out["grasp_baselines"][~out["grasp_mask"]] = torch.tensor([1.0, 0.0, 0.0])
    out["grasp_approaches"][~out["grasp_mask"]] = torch.tensor([0.0, 0.0, -1.0])
    return out


class SceneDataModule(L.LightningDataModule):
    """Train/val/test splits by scene of ``data_dir``, plus an optional OOD test set from ``ood_dir``.

    The test and OOD splits are read by :func:`vmfcontact.evaluate.evaluate` (through :func:`scene_loader`),
    the one evaluation loop after training. ``generate`` (a dict: ``num_scenes``, ``objects``, ``seed``,
    ``ood_num_scenes``, ``ood_objects``, ``workers``, ``sim``: the simulation settings, checked here) makes
    missing data on the fly with :func:`ensure_dataset` (used by ``experiment=smoke``). ``sample_seed``:
    reproducible, resumable sampling (see the module docstring; None: torch's global RNG and a shuffling
    loader). Scene files of the splits a stage uses are loaded once up front: a bad one raises
    (``on_bad_file=raise``) or is skipped with a warning naming it (``skip``).
    ``cache_scenes``: each split's dataset keeps its scenes in memory (see :class:`SceneDataset`).
    ``gripper``: the hand the run trains for (a config or a :class:`~vmfcontact.gripper.Gripper`): every
    scene file must be labelled for it, and generated data is; None: files are not checked, data is
    generated for the Franka hand.
    """

    def __init__(
        self,
        data_dir: str,
        ood_dir: str | None = None,
        num_points: int = 20000,
        num_gt_points: int = 8192,
        batch_size: int = 8,
        val_fraction: float = 0.1,
        test_fraction: float = 0.1,
        num_workers: int = 0,
        rotate: bool = True,
        jitter: float = 0.001,
        split_seed: int = 0,
        generate: dict | None = None,
        min_height: float | None = None,
        sample_seed: int | None = None,
        on_bad_file: str = "raise",
        cache_scenes: bool = False,
        gripper: Gripper | Mapping[str, Any] | None = None,
    ) -> None:
        super().__init__()
        for key, v in (
            ("batch_size", batch_size),
            ("num_points", num_points),
            ("num_gt_points", num_gt_points),
        ):
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"data.{key} must be a positive integer, got {v!r}")
        if isinstance(num_workers, bool) or not isinstance(num_workers, int) or num_workers < 0:
            raise ValueError(f"data.num_workers must be an integer >= 0, got {num_workers!r}")
        for key, v in (("val_fraction", val_fraction), ("test_fraction", test_fraction)):
            if not 0 <= float(v) < 1:
                raise ValueError(f"data.{key} must be in [0, 1), got {v!r}")
        if on_bad_file not in ("raise", "skip"):
            raise ValueError(f"data.on_bad_file must be raise or skip, got {on_bad_file!r}")
        if not data_dir:
            raise ValueError("data.data_dir is not set")
        self.sample_seed, self.on_bad_file = sample_seed, on_bad_file
        self._checked: dict[Path, bool] = {}
        self.data_dir, self.ood_dir = data_dir, ood_dir
        self.num_points, self.num_gt_points, self.batch_size = num_points, num_gt_points, batch_size
        self.val_fraction, self.test_fraction = val_fraction, test_fraction
        self.num_workers, self.rotate, self.jitter, self.split_seed = num_workers, rotate, jitter, split_seed
        self.generate = check_generate_config(generate) if generate else None
        self.min_height, self.cache_scenes = min_height, cache_scenes
        self.splits: dict[str, list[Path]] = {}
        self.gripper = None if gripper is None else gripper_from_config(gripper, "data.gripper")

    @classmethod
    def of_run(
        cls,
        data_cfg: Mapping[str, Any],
        data_dir: str | Path | None = None,
        ood_dir: str | Path | None = None,
        **kwargs: Any,
    ) -> SceneDataModule:
        """The scene splits a trained run used: ``data_cfg`` is its ``data`` config (``data_dir``, the
        val/test fractions and ``split_seed``); ``data_dir`` and ``ood_dir`` override its folders (no OOD
        set unless given); ``kwargs`` go to the constructor (e.g. ``gripper``)."""
        data_dir = data_dir if data_dir is not None else data_cfg.get("data_dir")
        if data_dir is None:
            raise ValueError("the run's data config has no data_dir: pass data_dir")
        return cls(
            str(data_dir),
            None if ood_dir is None else str(ood_dir),
            val_fraction=data_cfg.get("val_fraction", 0.1),
            test_fraction=data_cfg.get("test_fraction", 0.1),
            split_seed=data_cfg.get("split_seed", 0),
            **kwargs,
        )

    def prepare_data(self) -> None:
        if not self.generate:
            return
        g = self.generate
        seed, sim, workers = g.get("seed", 0), g.get("sim"), g.get("workers", 1)
        hand = self.gripper or FRANKA
        ensure_dataset(self.data_dir, g["num_scenes"], g["objects"], seed, sim, workers, hand)
        if self.ood_dir and g.get("ood_objects"):
            n = g.get("ood_num_scenes") or g["num_scenes"]
            ensure_dataset(self.ood_dir, n, g["ood_objects"], seed + 1, sim, workers, hand)

    def setup(self, stage: str | None = None) -> None:
        files = scene_files(self.data_dir)
        scenes = sorted({_scene_index(f) for f in files})
        perm = np.random.default_rng(self.split_seed).permutation(len(scenes))
        n_val = max(1, round(self.val_fraction * len(scenes))) if self.val_fraction > 0 else 0
        n_test = max(1, round(self.test_fraction * len(scenes))) if self.test_fraction > 0 else 0
        if n_val + n_test >= len(scenes):
            raise ValueError(
                f"{len(scenes)} scenes in {self.data_dir} are too few for val/test fractions "
                f"{self.val_fraction}/{self.test_fraction}: generate more scenes"
            )
        val = {scenes[i] for i in perm[:n_val]}
        test = {scenes[i] for i in perm[n_val : n_val + n_test]}
        self.splits = {
            "train": [f for f in files if _scene_index(f) not in val | test],
            "val": [f for f in files if _scene_index(f) in val],
            "test": [f for f in files if _scene_index(f) in test],
        }
        if self.ood_dir:
            self.splits["ood"] = scene_files(self.ood_dir)
        needed = {"fit": ("train", "val"), "validate": ("val",), "test": ("test", "ood")}.get(
            stage or "", tuple(self.splits)
        )
        for split in needed:
            if split in self.splits:
                self.splits[split] = self._good(self.splits[split])
        if "train" in needed and not self.splits["train"]:
            raise ValueError(f"no usable training scene files in {self.data_dir}")

    def _good(self, files: list[Path]) -> list[Path]:
        todo = [f for f in files if f not in self._checked]
        good, _ = check_scene_files(todo, self.on_bad_file, self.gripper)
        self._checked.update({f: f in set(good) for f in todo})
        return [f for f in files if self._checked[f]]

    def _start_step(self) -> int:
        trainer = getattr(self, "trainer", None)
        return int(trainer.global_step) if trainer is not None else 0

    def _loader(self, split: str, train: bool) -> DataLoader:
        files = self.splits[split]
        sampler = None
        if train and self.sample_seed is not None:
            world, rank = _world()
            sampler = ResumableSampler(
                len(files), self.batch_size, self.sample_seed, self._start_step, world, rank
            )
        return scene_loader(
            files,
            self.num_points,
            self.num_gt_points,
            self.batch_size,
            rotate=self.rotate and train,
            jitter=self.jitter if train else 0.0,
            min_height=self.min_height,
            seed=self.sample_seed,
            cache=self.cache_scenes,
            num_workers=self.num_workers,
            shuffle=train and sampler is None,
            sampler=sampler,
        )

    def train_dataloader(self) -> DataLoader:
        return self._loader("train", True)

    def val_dataloader(self) -> DataLoader:
        return self._loader("val", False)
