"""Simulated bin clearing with a trained model or a scripted baseline (Hydra CLI; ``conf/clear.yaml``).

    python -m vmfcontact.clear ckpt=PATH objects=everyday scene=pile rounds=10 objects_per_round=5 \
        sort=score|uncertainty seed=0 out=clear.json [frames=round0.gif]
    python -m vmfcontact.clear policy=oracle objects=blobs rounds=10      # or policy=random
    python -m vmfcontact.clear policy=oracle gripper=robotiq_2f85        # any conf/gripper hand

The model's hand is the one its checkpoint was trained for; ``gripper=NAME`` with a model is a check (an
error naming both when they differ, unless ``override_gripper=true``). The scripted policies use ``gripper``
(default: Franka).

Prints the rates and writes them, with every round and attempt, to ``out`` (atomically). The protocol is
in :mod:`vmfcontact.sim.clearing`; the policies (model, oracle, random) are here.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np

from vmfcontact import CONF_DIR
from vmfcontact.grasp import RANKING_ALIASES, RANKINGS, Grasps, check_fraction, ranking
from vmfcontact.gripper import FRANKA, Gripper, gripper_from_config
from vmfcontact.io import atomic_write_json
from vmfcontact.metrics import percent_with_interval as pct
from vmfcontact.sim.clearing import Observation
from vmfcontact.sim.gripper import SimHand
from vmfcontact.sim.labels import LabelConfig, label_grasps

if TYPE_CHECKING:
    from vmfcontact.predict import GraspPredictor

__all__ = [
    "run", "main", "POLICIES", "OPTIONS_RECORDED", "SCRIPTED_OPTIONS", "PREDATED", "ModelPolicy",
    "OraclePolicy", "RandomPolicy", "make_policy", "oracle_labels", "stale_reason", "stored_or_run",
    "compose_config", "prepare", "paired_difference", "rate_cells",
]  # fmt: skip

POLICIES = ("model", "oracle", "random")
# the clear options a result records beside its protocol (``options`` in the JSON)
OPTIONS_RECORDED = (
    "sort", "top_k", "pool", "min_score", "collision_check", "collision_margin",
    "collision_pregrasp_clearance", "stage_density", "width_offset", "certain_fraction", "direction_evidence",
)  # fmt: skip
# the recorded options a scripted policy runs with (the others are the model's)
SCRIPTED_OPTIONS = {"oracle": ("top_k",), "random": ()}
# what a run that predates an option ran with, where that is not the option's default today
PREDATED = {
    "width_offset": 0.0,  # the model's widths as predicted (today: vmfcontact.predict.WIDTH_OFFSET)
    "direction_evidence": "combined",  # a stage density moved the direction (today: only the certainty)
}
# options that change nothing for a checkpoint without a stage density (``model.stage_flow``)
STAGE_OPTIONS = ("direction_evidence",)


class ModelPolicy:
    """A trained model: grasps with score >= ``min_score``, ranked by ``sort`` (score | certainty |
    expected: ``Grasps.order``; "uncertainty", the earlier name of certainty, still accepted), one drawn at
    random among the ``top_k`` best (the paper's rule).

    ``pool``: with ``sort="certainty"``, only the ``pool`` best-scoring grasps are ranked by total certainty
    (None: all of them). Without it the most certain grasps are floor contacts: the floor is the most
    familiar surface and its normal agrees with the likelihood, so it is the most certain while the score says
    no grasp is possible (measured before the model saw only points above the table: 0% success).

    ``certain_fraction``: only the more certain fraction of the ``pool`` best-scoring grasps is ranked
    (:meth:`Grasps.most_certain`; 0.5: those at least as certain as the pool's median; None: no gate).
    Measured on first views and in clearing (``results/cpu/README.md``, "Stop 41"): it helps on the household
    piles and not on blobs piles, so it is an option, not the default.

    ``collision_check``: drop grasps whose swept hand hits the observed cloud (``GraspPredictor.predict``);
    the table's height is known here (z = 0), as on a calibrated robot.
    """

    def __init__(
        self,
        predictor: GraspPredictor,
        sort: str = "score",
        top_k: int = 10,
        min_score: float = 0.0,
        pool: int | None = 50,
        collision_check: bool = True,
        certain_fraction: float | None = None,
    ) -> None:
        sort = ranking(sort)  # a ValueError for an unknown one, a warning for an earlier name
        if pool is not None and pool < top_k:
            raise ValueError(f"pool ({pool}) must be None or >= top_k ({top_k})")
        if certain_fraction is not None:
            certain_fraction = check_fraction(certain_fraction, "certain_fraction")
            if not predictor.has_flow:
                raise ValueError("certain_fraction needs a model with a flow (its grasps have no certainty)")
        self.certain_fraction = certain_fraction
        self.predictor, self.sort, self.top_k, self.min_score = predictor, sort, int(top_k), float(min_score)
        self.pool = None if pool is None else int(pool)
        self.collision_check = bool(collision_check)
        self.name = (
            f"model[{sort}|top{pool}]" if sort == "certainty" and pool is not None else f"model[{sort}]"
        )
        if self.certain_fraction is not None:
            self.name += f"[certain {self.certain_fraction:g} of {'all' if pool is None else f'top{pool}'}]"
        if not self.collision_check:
            self.name += "[no collision check]"

    def candidates(self, obs: Observation, rng: np.random.Generator) -> Grasps | None:
        """The view's grasps this policy ranks (None when the cloud is too small): the model's, collision-
        checked, with score >= ``min_score``; with ``sort="certainty"`` or a ``certain_fraction`` only the
        ``pool`` best by score, and of those the ``certain_fraction`` most certain."""
        if len(obs.points) < self.predictor.min_points:
            return None
        grasps = self.predictor.predict(
            obs.points,
            obs.normals,
            viewpoint=obs.camera_pose[:3, 3],
            seed=int(rng.integers(2**31)),
            table_height=0.0,
            collision_check=self.collision_check,
        )
        grasps = grasps.threshold(min_score=self.min_score)
        if self.pool is not None and (self.sort == "certainty" or self.certain_fraction is not None):
            grasps = grasps.ranked("score")[: self.pool]
        if self.certain_fraction is not None:
            grasps = grasps.most_certain(self.certain_fraction)
        return grasps

    def propose(self, obs: Observation, rng: np.random.Generator) -> Grasps | None:
        grasps = self.candidates(obs, rng)
        if grasps is None:
            return None
        pick = grasps.select(self.top_k, self.sort, rng)
        return pick if len(pick) else None


class OraclePolicy:
    """Scripted oracle: ground-truth antipodal grasps of the current scene (full state: every object's mesh
    and pose), collision-checked against the scene; one drawn among the ``top_k`` by friction-cone margin."""

    name = "oracle"

    def __init__(self, top_k: int = 10, labels: LabelConfig | None = None, gripper: Gripper = FRANKA) -> None:
        """labels: the sampler's options (the clear CLI passes :func:`oracle_labels`: checked at the
        protocol's opening); default: :class:`LabelConfig`'s with 16 collision-free pairs per object.
        gripper: the hand."""
        self.top_k, self.gripper = int(top_k), gripper
        self.labels = labels or LabelConfig(pairs_per_object=16)

    def ground_truth(self, obs: Observation, rng: np.random.Generator) -> Grasps:
        """Every collision-free ground-truth grasp of the live scene (``label_grasps`` with these options)."""
        hand = SimHand(obs.scene.client, gripper=self.gripper)
        try:
            acc, _ = label_grasps(obs.scene, self.labels, rng, hand)
        finally:
            hand.remove()
        return acc

    def propose(self, obs: Observation, rng: np.random.Generator) -> Grasps | None:
        acc = self.ground_truth(obs, rng)
        if len(acc) == 0:
            return None
        return acc.select(self.top_k, "score", rng)


class RandomPolicy:
    """Random grasps: a random observed point as the contact, a uniformly random baseline, a random approach
    perpendicular to it from above (a_z <= 0), a width uniform in [1 cm, the gripper's opening]."""

    name = "random"

    def __init__(self, gripper: Gripper = FRANKA) -> None:
        self.gripper = gripper

    def propose(self, obs: Observation, rng: np.random.Generator) -> Grasps | None:
        if len(obs.points) == 0:
            return None
        c = obs.points[rng.integers(len(obs.points))]
        b = rng.normal(size=3)
        b /= np.linalg.norm(b)
        a = np.cross(b, rng.normal(size=3))
        a /= np.linalg.norm(a)
        a = -a if a[2] > 0 else a
        w = np.array([rng.uniform(0.01, self.gripper.max_width)])
        return Grasps.from_arrays(c[None], b[None], a[None], w, depth=self.gripper.depth)


def oracle_labels(cfg: dict[str, Any]) -> LabelConfig:
    """The oracle's label options in a clear config: ``sim.labels`` (margin, the way in) with the hand
    checked at the opening the protocol executes (``protocol.pregrasp_clearance``; None: fully open) and
    16 collision-free pairs per object (it only needs the best few)."""
    from vmfcontact.sim.clearing import ClearingConfig
    from vmfcontact.sim.pipeline import GenConfig

    labels = GenConfig.from_dict(cfg["sim"]).labels if cfg.get("sim") else LabelConfig()
    protocol = cfg.get("protocol") or {}
    opening = protocol.get("pregrasp_clearance", ClearingConfig.pregrasp_clearance)
    return replace(labels, pairs_per_object=16, pregrasp_clearance=opening)


def make_policy(cfg: dict[str, Any]):
    """The grasp policy a clear config describes; its ``gripper`` attribute is the hand that executes it."""
    name = cfg["policy"]
    if name not in POLICIES:
        raise ValueError(f"policy must be one of {POLICIES}, got {name!r}")
    gripper = gripper_from_config(cfg["gripper"], "gripper") if cfg.get("gripper") else None
    if name == "oracle":
        return OraclePolicy(cfg["top_k"], labels=oracle_labels(cfg), gripper=gripper or FRANKA)
    if name == "random":
        return RandomPolicy(gripper or FRANKA)
    from vmfcontact.predict import WIDTH_OFFSET, GraspPredictor

    if cfg["sort"] not in RANKINGS and cfg["sort"] not in RANKING_ALIASES:  # before the checkpoint load
        raise ValueError(f"sort must be one of {RANKINGS}, got {cfg['sort']!r}")
    if not cfg.get("ckpt"):
        raise ValueError("policy=model needs ckpt=PATH (a checkpoint written by train.py)")

    predictor = GraspPredictor.from_checkpoint(
        cfg["ckpt"],
        device=cfg.get("device", "cpu"),
        collision_margin=float(cfg.get("collision_margin", 0.004)),
        gripper=gripper,
        override_gripper=bool(cfg.get("override_gripper", False)),
        pregrasp_clearance=cfg.get("collision_pregrasp_clearance", 0.02),
        width_offset=float(cfg.get("width_offset", WIDTH_OFFSET)),
        direction_evidence=cfg.get("direction_evidence", "flow"),
    )
    if not cfg.get("stage_density", True):  # the ablation: the flow's evidence alone
        if getattr(predictor.model, "stage_flow", None) is None:
            raise ValueError("stage_density=false: the checkpoint has no stage density (model.stage_flow)")
        predictor.model.stage_flow = None
    return ModelPolicy(
        predictor,
        cfg["sort"],
        cfg["top_k"],
        cfg["min_score"],
        cfg.get("pool"),
        bool(cfg.get("collision_check", True)),
        cfg.get("certain_fraction"),
    )


def compose_config(overrides: Sequence[str]) -> dict[str, Any]:
    """``conf/clear.yaml`` with ``overrides`` (as on the command line), resolved to plain containers."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    with initialize_config_dir(CONF_DIR, version_base="1.3"):
        return OmegaConf.to_container(compose("clear", overrides=list(overrides)), resolve=True)


def prepare(cfg: dict[str, Any]) -> tuple[Any, Any, Any]:
    """What a (resolved) clear config runs, its options checked: ``(policy, objects, protocol)``, the
    :class:`~vmfcontact.sim.clearing.ClearingConfig` with the policy's hand."""
    from vmfcontact.sim.objects import load_object_set

    layout = cfg.get("layout", "pile")
    if cfg.get("scene") is not None:  # the option's earlier name
        warnings.warn("clear's option scene= is now called layout=", FutureWarning, stacklevel=2)
        layout = cfg["scene"]
    if layout not in ("pile", "packed"):
        raise ValueError(f"layout must be 'pile' or 'packed', got {layout!r}")
    from vmfcontact.cli import check_output_path

    for key in ("rounds", "objects_per_round"):
        v = cfg[key]
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"{key} must be an integer >= 1, got {v!r}")
    if cfg.get("out"):  # checked before the rounds run: nothing is half-written
        check_output_path(cfg["out"], "out", (".json",))
    if cfg.get("frames"):
        check_output_path(cfg["frames"], "frames", (".gif", ".png"))
    protocol = _protocol(cfg, layout)
    policy = make_policy(cfg)
    gripper = policy.predictor.gripper if isinstance(policy, ModelPolicy) else policy.gripper
    return policy, load_object_set(cfg["objects"]), replace(protocol, gripper=gripper)


def _protocol(cfg: dict[str, Any], layout: str) -> Any:
    """The :class:`~vmfcontact.sim.clearing.ClearingConfig` of a (resolved) clear config, with its
    ``sim`` at ``layout`` (the Franka hand: :func:`prepare` gives it the policy's)."""
    from vmfcontact.sim.clearing import ClearingConfig
    from vmfcontact.sim.pipeline import GenConfig

    sim = GenConfig.from_dict({**cfg["sim"], "scene": {**cfg["sim"]["scene"], "layout": layout}})
    return ClearingConfig(objects_per_round=int(cfg["objects_per_round"]), sim=sim, **cfg["protocol"])


def run(cfg: dict[str, Any]) -> dict[str, Any]:
    """Run the rounds a (resolved) clear config describes; returns the result written to ``cfg["out"]``."""
    from vmfcontact.sim.clearing import run_clearing, save_frames

    policy, objects, protocol = prepare(cfg)
    gripper, layout = protocol.gripper, protocol.sim.scene.layout
    record = int(cfg["frames_round"]) if cfg.get("frames") else None
    print(
        f"[vmfcontact.clear] {policy.name} on {objects.name} ({layout}): {cfg['rounds']} rounds x "
        f"{cfg['objects_per_round']} objects, seed {cfg['seed']}, gripper {gripper.name}",
        flush=True,
    )
    res = run_clearing(
        policy,
        objects,
        protocol,
        int(cfg["rounds"]),
        int(cfg["seed"]),
        record,
        bool(cfg.get("progress", True)),
    )
    frames = res.pop("frames", None)
    res["ckpt"] = cfg.get("ckpt") if cfg["policy"] == "model" else None
    res["sort"] = cfg["sort"] if cfg["policy"] == "model" else None
    res["gripper"] = gripper.name
    res["options"] = {k: cfg.get(k) for k in OPTIONS_RECORDED}
    res["objects_config"] = cfg["objects"]
    if cfg.get("frames") and frames:
        res["frames"] = save_frames(frames, cfg["frames"])
    if cfg.get("out"):
        atomic_write_json(cfg["out"], res, indent=2)
    print(table([res]))
    return res


def _flat(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested mappings as ``{"a.b": value}``, sequences as lists (a JSON round trip's form)."""
    out: dict[str, Any] = {}
    for key, value in d.items():
        if isinstance(value, Mapping):
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = list(value) if isinstance(value, (list, tuple)) else value
    return out


def _first_difference(
    stored: Mapping[str, Any], now: Mapping[str, Any], default: Mapping[str, Any], prefix: str
) -> str | None:
    """The first key of ``now`` that ``stored`` records differently; a key ``stored`` lacks (it predates
    the option) counts as its value in ``default``."""
    stored, default = _flat(stored), _flat(default)
    for key, value in _flat(now).items():
        was = stored.get(key, default.get(key))
        if was != value:
            return f"{prefix}{key}={_short(was)}, where the run would now use {_short(value)}"
    return None


def _short(value: Any, n: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= n else text[: n - 3] + "..."


def _what_runs(sim: Mapping[str, Any], policy: str) -> dict[str, Any]:
    """The part of a clear run's ``sim`` settings its policy runs with: the scene and camera; and for the
    oracle the labels, less what :func:`oracle_labels` sets (the pairs kept, and the opening: the
    protocol's, compared on its own)."""
    sim = dict(sim)
    labels = sim.pop("labels", {})
    if policy == "oracle":
        sim["labels"] = {
            k: v for k, v in labels.items() if k not in ("pairs_per_object", "pregrasp_clearance")
        }
    return sim


def _same_path(a: Any, b: Any) -> bool:
    return a == b or (
        a is not None and b is not None and os.path.realpath(str(a)) == os.path.realpath(str(b))
    )


def _has_stage_density(ckpt: str | os.PathLike) -> bool:
    """Whether the checkpoint at ``ckpt`` has a stage density (False when it cannot be read: the run fails
    there, naming the problem)."""
    from vmfcontact.checkpoint import CheckpointError, read_checkpoint

    try:
        cfg = read_checkpoint(ckpt).get("vmfcontact_config") or {}
    except CheckpointError:
        return False
    return bool((cfg.get("model") or {}).get("stage_flow"))


def stale_reason(result: Mapping[str, Any], overrides: Sequence[str]) -> str | None:
    """Why a stored clear result (its JSON) is not what ``python -m vmfcontact.clear <overrides>`` runs now;
    None when they agree. Benchmarks that resume from stored runs reuse only those that agree. Compared, in
    this order, where the result records them: policy, checkpoint, objects, layout, rounds, seed and hand;
    every ``protocol.<key>`` (one it does not record: a run from before the option, stale); the objects'
    options (``objects.scale`` etc., not the mesh folder's path) and every ``sim.<key>``; the clear options of
    :data:`OPTIONS_RECORDED` (for a scripted policy only those it runs with, :data:`SCRIPTED_OPTIONS`). An
    object, sim or clear option the run predates counts as its default today (options are added with the
    behaviour before them as their default), or as :data:`PREDATED` says where that default has changed since;
    a model run from before options were recorded is judged on those changed defaults alone. The options of
    :data:`STAGE_OPTIONS` are compared only when the checkpoint has a stage density."""
    cfg = compose_config(overrides)
    layout = cfg.get("layout") if cfg.get("scene") is None else cfg["scene"]
    gripper = (cfg.get("gripper") or {}).get("name")
    now = {
        "policy": cfg["policy"],
        "ckpt": cfg.get("ckpt") if cfg["policy"] == "model" else None,
        "objects": cfg["objects"]["name"],
        "layout": layout,
        "rounds": cfg["rounds"],
        "seed": cfg["seed"],
        # a scripted policy's hand (Franka unless named); a model's is its checkpoint's, checked on loading
        "gripper": (gripper or FRANKA.name) if cfg["policy"] != "model" else None,
    }
    for key, value in now.items():
        was = result.get(key)
        if key == "policy" and isinstance(was, str):
            was = was.split("[")[0]  # the model's name carries its ranking: "model[score]"
        same = was == value or (key == "ckpt" and _same_path(was, value))
        if was is not None and value is not None and not same:
            return f"{key}={was!r}, where the run would now use {value!r}"
    stored = result.get("config") or {}
    for key, value in cfg["protocol"].items():
        if key not in stored:
            return f"no protocol.{key} recorded (a run from before the option)"
        if stored[key] != value:
            return f"protocol.{key}={stored[key]!r}, where the run would now use {value!r}"
    # today's defaults for what the command chose: its object set (the group option), layout, round size
    chosen = ("objects", "layout", "scene", "objects_per_round")
    defaults = compose_config([o for o in overrides if o.split("=", 1)[0] in chosen])

    def no_path(objects: Mapping[str, Any]) -> dict[str, Any]:  # the mesh folder moves between machines
        return {k: v for k, v in objects.items() if k != "path"}

    objects = no_path(result.get("objects_config", defaults["objects"]))
    why = _first_difference(objects, no_path(cfg["objects"]), defaults["objects"], "objects.")
    if why is None and "sim" in result:  # a run from before the sim was recorded: judged by the rest
        why = _first_difference(
            *(
                _what_runs(sim, cfg["policy"])
                for sim in (result["sim"], _protocol(cfg, layout).round_sim().to_dict())
            ),
            _what_runs(_protocol(defaults, layout).round_sim().to_dict(), cfg["policy"]),
            "sim.",
        )
    if why:
        return why
    options = result.get("options")
    keys = SCRIPTED_OPTIONS.get(cfg["policy"], OPTIONS_RECORDED)
    if options is None:  # a run from before options were recorded: only what it surely ran with is known
        options, keys = {}, [k for k in keys if k in PREDATED]
    if cfg["policy"] == "model" and cfg.get("ckpt") and not _has_stage_density(cfg["ckpt"]):
        keys = [k for k in keys if k not in STAGE_OPTIONS]
    for key in keys:
        value = options.get(key, PREDATED.get(key, defaults.get(key)))  # one the run predates: its behaviour
        if key in cfg and cfg[key] != value:
            return f"{key}={value!r}, where the run would now use {cfg[key]!r}"
    return None


def stored_or_run(
    path: str | os.PathLike,
    overrides: Sequence[str],
    tag: str = "clear",
    cwd: str | os.PathLike | None = None,
) -> dict[str, Any]:
    """The clear result at ``path`` (``out=path`` is among ``overrides``): the stored JSON when it is what
    ``python -m vmfcontact.clear <overrides>`` runs now, else that command run in a subprocess (from
    ``cwd``; its stdout dropped). A stored result it does not match (:func:`stale_reason`) stops the caller
    with ``SystemExit`` naming the difference, and stays as it was."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    path = Path(path)
    if path.exists():
        why = stale_reason(json.loads(path.read_text()), overrides)
        if why:
            raise SystemExit(
                f"[{tag}] {path} was run with {why}: move it away or choose another --out (nothing was "
                "changed)"
            )
    else:
        cmd = [sys.executable, "-m", "vmfcontact.clear", *overrides]
        print(f"[{tag}] " + " ".join(cmd[1:]), flush=True)
        subprocess.run(cmd, check=True, cwd=cwd, stdout=subprocess.DEVNULL)
    return json.loads(path.read_text())


def rate_cells(result: Mapping[str, Any]) -> str:
    """A clearing result's markdown cells ``success % (95% CI) | clearing % (95% CI) | attempts | held /
    dropped / collision`` (the benchmarks' tables)."""
    o = result["outcomes"]
    return (
        f"{pct(result['successes'], result['attempts'])} | {pct(result['cleared'], result['placed'])} | "
        f"{result['attempts']} | {o.get('held', 0)} / {o.get('dropped', 0)} / {o.get('collision', 0)}"
    )


def table(results: list[dict[str, Any]]) -> str:
    """A markdown table of clearing results (one row each)."""
    lines = [
        "| policy | objects | layout | rounds | attempts | success rate % (95% CI) | clearing rate % "
        "(95% CI) | held / dropped / collision |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        o = r["outcomes"]
        lines.append(
            f"| {r['policy']} | {r['objects']} | {r['layout']} | {r['rounds']} | {r['attempts']} | "
            f"{pct(r['successes'], r['attempts'])} | {pct(r['cleared'], r['placed'])} | "
            f"{o['held']} / {o['dropped']} / {o['collision']} |"
        )
    return "\n".join(lines)


def _paired_counts(a: Mapping[str, Any], b: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """The rounds two results share, as counts ``(rounds, 4)`` each: cleared, placed, held, attempts.
    Raises ValueError naming the difference when they are not the same piles (:func:`paired_difference`)."""
    for key in ("objects", "layout", "seed"):
        if a.get(key) != b.get(key):
            raise ValueError(f"the runs are of different {key}: {a.get(key)!r} and {b.get(key)!r}")
    scene_a, scene_b = ((r.get("sim") or {}).get("scene") or {} for r in (a, b))
    for key in sorted(set(scene_a) | set(scene_b)):  # a setting a run predates is None (its default)
        if scene_a.get(key) != scene_b.get(key):
            raise ValueError(
                f"the runs' piles differ: sim.scene.{key} = {scene_a.get(key)!r} and {scene_b.get(key)!r}"
            )
    ra = {r["index"]: r for r in a["round_records"]}
    rb = {r["index"]: r for r in b["round_records"]}
    rounds = sorted(set(ra) & set(rb))
    if not rounds:
        raise ValueError("the runs share no round")
    for i in rounds:
        if ra[i]["num_placed"] != rb[i]["num_placed"]:
            raise ValueError(
                f"round {i} places {ra[i]['num_placed']} objects in one run and {rb[i]['num_placed']} in the "
                "other: not the same piles"
            )

    def counts(recs: Mapping[int, Any]) -> np.ndarray:
        return np.array(
            [
                (
                    r["cleared"],
                    r["num_placed"],
                    sum(t["outcome"] == "held" for t in r["attempts"]),
                    len(r["attempts"]),
                )
                for r in (recs[i] for i in rounds)
            ],
            dtype=np.float64,
        )

    return counts(ra), counts(rb)


def paired_difference(
    a: Mapping[str, Any] | Sequence[Mapping[str, Any]],
    b: Mapping[str, Any] | Sequence[Mapping[str, Any]],
    n_boot: int = 4000,
    seed: int = 0,
) -> dict[str, Any]:
    """``b`` minus ``a``, two clearing results (``run``'s dicts) of the same rounds, paired by round.

    Round r of a seed starts from the same pile whatever the policy (``sim.clearing.open_round``), so two
    runs of the same objects, layout and seed can be compared round by round. The tables' Wilson intervals
    treat every object or attempt as independent, of the others and of the other run; this resamples whole
    rounds, which keeps both the pairing and the correlation within a round. Both rates are ratios of sums
    over the rounds the two share (clearing: objects cleared / placed; success: held / attempts), in points
    (%), with 95% percentile intervals of a bootstrap over those rounds (``n_boot`` resamples, ``seed``), and
    the two-sided p of a permutation test that swaps the two runs' counts within each round at random. When
    only a few rounds differ (two near-identical policies) the bootstrap interval is too narrow: four rounds
    that all differ one way exclude zero from it, while the swap test gives them p = 2 / 16.

    ``a`` and ``b`` may also be equally long lists of results, paired in order (e.g. the settings of a
    table): the rates are then pooled over every pair's shared rounds, and the bootstrap resamples each
    pair's rounds within that pair, so every setting keeps its number of rounds.

    Returns ``{"rounds", "same" (rounds with equal cleared and held counts), "clearing": (diff, lo, hi, p),
    "success": (diff, lo, hi, p)}``. Raises ValueError naming the difference when the runs are of other
    objects, layouts, seeds or scene settings (``sim.scene``, e.g. object scales), share no round, or place
    different numbers of objects in a shared round (with lists: naming the pair, from 1), or when the lists
    differ in length or are empty.
    """
    if isinstance(a, Mapping) or isinstance(b, Mapping):
        if not (isinstance(a, Mapping) and isinstance(b, Mapping)):
            raise ValueError("give two results, or two lists of results")
        pairs = [_paired_counts(a, b)]
    else:
        if len(a) != len(b) or not len(a):
            raise ValueError(f"give two equally long, non-empty lists of results, got {len(a)} and {len(b)}")
        pairs = []
        for k, (x, y) in enumerate(zip(a, b), 1):
            try:
                pairs.append(_paired_counts(x, y))
            except ValueError as e:
                raise ValueError(f"pair {k}: {e}") from None
    ca, cb = (np.concatenate([p[i] for p in pairs]) for i in (0, 1))
    rng = np.random.default_rng(seed)
    start, resampled = 0, []
    for p in pairs:  # each pair's rounds resampled among themselves
        n = len(p[0])
        resampled.append(start + rng.integers(n, size=(n_boot, n)))
        start += n
    pick = np.concatenate([np.arange(len(ca))[None], np.concatenate(resampled, axis=1)])
    sa, sb = ca[pick].sum(1), cb[pick].sum(1)  # (1 + n_boot, 4): the run itself, then the resamples

    def diff(xa: np.ndarray, xb: np.ndarray, num: int, den: int) -> np.ndarray:
        with np.errstate(invalid="ignore", divide="ignore"):
            return 100.0 * (xb[..., num] / xb[..., den] - xa[..., num] / xa[..., den])

    def swap_p(num: int, den: int) -> float:
        """Two-sided p of the rounds' labels swapped at random (exact over the rounds whose counts differ,
        up to 2^16 assignments; else 20000 random ones)."""
        observed = abs(diff(ca.sum(0), cb.sum(0), num, den))
        if not np.isfinite(observed):  # a run without any attempt: no rate to compare
            return float("nan")
        k = np.flatnonzero((ca[:, [num, den]] != cb[:, [num, den]]).any(1))
        if len(k) == 0:
            return 1.0
        if len(k) <= 16:
            flip = (np.arange(2 ** len(k))[:, None] >> np.arange(len(k))) & 1
        else:
            flip = rng.integers(2, size=(20000, len(k)))
        fixed = ca.sum(0) - ca[k].sum(0), cb.sum(0) - cb[k].sum(0)
        xa = fixed[0] + np.where(flip[..., None], cb[k], ca[k]).sum(1)
        xb = fixed[1] + np.where(flip[..., None], ca[k], cb[k]).sum(1)
        return float(np.mean(np.abs(diff(xa, xb, num, den)) >= observed - 1e-9))

    def points(num: int, den: int) -> tuple[float, float, float, float]:
        d = diff(sa, sb, num, den)
        lo, hi = np.nanquantile(d[1:], [0.025, 0.975])
        return float(d[0]), float(lo), float(hi), swap_p(num, den)

    same = int(((ca[:, 0] == cb[:, 0]) & (ca[:, 2] == cb[:, 2])).sum())
    return {"rounds": len(ca), "same": same, "clearing": points(0, 1), "success": points(2, 3)}


def main() -> None:
    """Hydra entry point."""
    import hydra
    from omegaconf import DictConfig, OmegaConf

    @hydra.main(config_path=CONF_DIR, config_name="clear", version_base="1.3")
    def _main(cfg: DictConfig) -> None:
        try:
            run(OmegaConf.to_container(cfg, resolve=True, throw_on_missing=True))
        except (OSError, ValueError) as e:  # also CheckpointError, MeshError, an unwritable out
            raise SystemExit(f"[vmfcontact.clear] error: {e}") from e

    _main()


if __name__ == "__main__":
    main()
