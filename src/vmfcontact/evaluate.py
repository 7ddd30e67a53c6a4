"""Evaluate a trained checkpoint on the in-distribution test split and the OOD set -> ``eval.json``.

    python -m vmfcontact.evaluate run_dir=outputs/pointnext_bayes_recontrue/2026-01-01_00-00-00
    python -m vmfcontact.evaluate ckpt=PATH/checkpoints/last.ckpt [data_dir=...] [ood_dir=...] [batch_size=8]
        [out=...] [seed=0] [log_evidence_range=LO,HI] [stage_density=false] [direction_evidence=flow|combined]

What it reports (per split ``test`` and ``ood``; the same keys as ``metrics.json``, computed by the training
module's own metric code, :class:`vmfcontact.lit.module.EvalMetrics`): ``one_minus_cos`` and
``angle_deg`` of the predicted baseline (``GraspOutput.direction``) on contacts matched to a ground-truth
grasp (``objective.targets``), AUSC/AUSE in degrees ranked by aleatoric (``-kappa``), epistemic
(``-log_evidence``) and total (``GraspOutput.total_uncertainty``) uncertainty, with ``gap_<kind>``: the part
of the random-to-oracle AUSC gap each ranking closes (1 = oracle, 0 = random) and ``gap_<kind>_ci`` its 95%
interval, scenes resampled (:func:`vmfcontact.metrics.gap_interval`: on a test split of a dozen scenes it
is 0.25-0.35 wide, so one split's gap says little about another's), ``score_ap``, ``width_mae``
(m) and the mean ``log_evidence``.

``ood_detection``: AUROC and AUPR of uncertainty scores separating OOD (positive) from test objects, per
contact (contacts on object points only), per object and per scene (means; :mod:`vmfcontact.metrics.ood`):
at the top level the epistemic score ``-log m``; under ``aleatoric`` (``-kappa``) and ``total`` (the total
uncertainty) the same for the other two. Without a flow (cosine, NLL) the epistemic fields are null.

``ood_dir`` may list several sets (``ood_dir=[data/blobs,data/egad]``, e.g. mesh folders training never
saw, generated with ``python -m vmfcontact.generate objects=dir objects.path=...``): ``ood`` and
``ood_detection`` are the first set's, ``ood_sets`` holds every set's (by folder name). Pictures beside
``eval.json``: ``sparsification_<split>.png`` and ``log_evidence.png`` (ID vs each OOD set, per contact).

``log_evidence_range=LO,HI`` evaluates with another clamp of ``log m`` than the checkpoint's (nats; the
upper end at most 44, where the exact posterior update would overflow float32): contacts tied at a clamp
rank nothing, so a clamp the evidence reaches hides part of its separation. ``stage_density=false``
evaluates a model with a stage density (``stage_flow=stage2`` in training) on its flow's evidence alone.
With a stage density the errors are of the direction the predictor executes, the flow evidence's posterior
(``direction_evidence=flow``, :data:`vmfcontact.nn.model.DIRECTION_EVIDENCE`); ``combined``: the full
posterior's. The uncertainties are the full posterior's either way.

The test split is the one :class:`SceneDataModule` makes from ``data_dir`` with the checkpoint's stored
``split_seed`` and fractions; evaluation uses no rotation or jitter and a fixed seed for point sampling.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import torch
from torch import Tensor
from torch.utils.data import DataLoader

from vmfcontact.checkpoint import load_checkpoint
from vmfcontact.cli import parse_key_values
from vmfcontact.data.datamodule import SceneDataModule, scene_loader
from vmfcontact.distributions.posterior import SHORT_NAMES, UNCERTAINTIES
from vmfcontact.gripper import gripper_from_config
from vmfcontact.io import atomic_write_json
from vmfcontact.lit.module import EvalMetrics
from vmfcontact.metrics import angular_error_deg, gap_interval, plot_sparsification
from vmfcontact.metrics.ood import GROUPINGS, ContactScores, detect, ood_detection, plot_score_histogram
from vmfcontact.nn.model import VmfContact
from vmfcontact.objective import GraspObjective

__all__ = [
    "evaluate_split",
    "matched_pairs",
    "scene_ids",
    "evaluation_loader",
    "uncertainty_scores",
    "ood_detection",
    "ood_summary",
    "evaluate",
    "main",
    "ENCODER_NAMES",
    "METRIC_KEYS",
]

# encoder class -> the config option name used in run directories and Table I
ENCODER_NAMES = {"PointNet2Encoder": "pointnet2", "PointNeXtEncoder": "pointnext", "SPoTrEncoder": "spotr"}
# every per-split key eval.json carries (null where it does not apply)
METRIC_KEYS = (
    "one_minus_cos", "angle_deg", "ausc_al", "ause_al", "gap_al", "ausc_ep", "ause_ep", "gap_ep",
    "ausc_total", "ause_total", "gap_total", "score_ap", "width_mae", "log_evidence",
    "log_evidence_at_max",
)  # fmt: skip
# OOD scores per contact (higher = more likely OOD): the sparsification rankings' uncertainties (AUROC only
# depends on their order), by the names eval.json uses (the one definition: distributions.posterior)
OOD_SCORES = UNCERTAINTIES


def _finite_or_none(v: Any) -> Any:
    return None if isinstance(v, float) and not math.isfinite(v) else v


def scene_ids(batch: dict[str, Tensor], first: int = 0) -> Tensor:
    """``(B,)`` each cloud's scene index (a scene's views share it, and its objects); where the files carry
    none, ``first, first + 1, ...`` (each cloud its own scene)."""
    scene = batch.get("scene_index")
    if scene is None or bool((scene < 0).any()):
        return first + torch.arange(batch["points"].shape[0])
    return scene


def matched_pairs(
    out: Any, targets: Any, uncertainties: dict[str, Tensor], scenes: Tensor
) -> dict[str, Tensor]:
    """The matched contacts of a batch, 1-D each: ``error`` (degrees, of ``out.direction``), ``scene`` (from
    ``scenes`` ``(B,)``) and every ``uncertainties`` entry ``(B, N')``; what the gaps' intervals resample."""
    m = targets.matched
    rows = {
        "error": angular_error_deg(out.direction[m], targets.baseline[m]),
        "scene": scenes.view(-1, 1).expand_as(m)[m],
    }
    rows.update({k: v[m] for k, v in uncertainties.items()})
    return {k: v.detach() for k, v in rows.items()}


def uncertainty_scores(out: Any, with_flow: bool) -> dict[str, Tensor]:
    """:data:`OOD_SCORES` of a model output, each ``(B, N')``; ``epistemic`` only ``with_flow``."""
    return {n: f(out) for n, f in OOD_SCORES.items() if with_flow or n != "epistemic"}


@torch.no_grad()
def evaluate_split(
    model: VmfContact, objective: GraspObjective, loader: DataLoader, progress: str | None = None
) -> tuple[dict[str, float | None], dict[str, dict[str, Tensor]], ContactScores]:
    """Metrics of one set of scenes; with ``progress`` (the set's name) a status line every ~10% of the
    batches (``[vmfcontact.evaluate] test: 12/24 scenes, 3.1 s``).

    Returns (metrics by :data:`METRIC_KEYS` plus ``num_scenes`` and ``num_matched``; None where undefined,
    e.g. errors and ``score_ap`` without matched contacts; sparsification curves by kind; the
    :data:`OOD_SCORES` of every contact on an object point, with its scene and object; ``epistemic`` only with
    a flow).
    """
    with_flow = model.flow is not None
    # this process's data only, also under a DDP process group
    metrics = EvalMetrics.for_model(model, None, sync=False)
    scores = ContactScores()
    num_matched = 0
    pairs: dict[str, list[Tensor]] = {}  # matched contacts' error, scene and uncertainties, for the intervals
    start, num_batches = time.monotonic(), len(loader)
    every = max(1, num_batches // 10)
    for i, batch in enumerate(loader, 1):
        out = model(batch["points"], batch["normals"], use_folding=False)
        t = objective.targets(out, batch)
        metrics.update(out, t, objective.score_target(t))
        num_matched += int(t.matched.sum())
        unc = uncertainty_scores(out, with_flow)
        for k, v in matched_pairs(out, t, unc, scene_ids(batch, scores.num_scenes)).items():
            pairs.setdefault(k, []).append(v)
        scores.add(unc, torch.gather(batch["point_object_ids"], 1, out.index))
        if progress is not None and (i % every == 0 or i == num_batches):
            print(
                f"[vmfcontact.evaluate] {progress}: {scores.num_scenes}/{len(loader.dataset)} scenes, "
                f"{time.monotonic() - start:.1f} s",
                flush=True,
            )
    vals, curves = metrics.compute()
    res: dict[str, float | None] = {k: _finite_or_none(vals.get(k)) for k in METRIC_KEYS}
    res["num_scenes"], res["num_matched"] = scores.num_scenes, num_matched
    cat = {k: torch.cat(v) for k, v in pairs.items()}
    for kind, short in SHORT_NAMES.items():
        res[f"gap_{short}_ci"] = None
        if kind in cat and res.get(f"gap_{short}") is not None:
            lo, hi = gap_interval(cat["error"], cat[kind], cat["scene"])
            res[f"gap_{short}_ci"] = [_finite_or_none(lo), _finite_or_none(hi)]
    return res, curves, scores


def _detection(id_scores: ContactScores, ood_scores: ContactScores) -> dict[str, Any]:
    """eval.json's ``ood_detection``: the epistemic score at the top level, the others by name."""
    null = {g: {"auroc": None, "aupr": None} for g in GROUPINGS}
    res: dict[str, Any] = {"score": "-log_evidence"}
    res.update(detect(id_scores, ood_scores, "epistemic") if "epistemic" in id_scores.scores else null)
    for name in ("aleatoric", "total"):
        res[name] = detect(id_scores, ood_scores, name)
    return res


def _as_list(dirs: str | Path | list[str | Path]) -> list[Path]:
    """Directories from a list, a path or a comma-separated string (``"[a,b]"`` too)."""
    if isinstance(dirs, (str, Path)):
        dirs = [x for x in str(dirs).strip("[]").split(",") if x.strip()]
    return [Path(str(d).strip()) for d in dirs]


def _set_names(dirs: list[Path]) -> list[str]:
    """Unique names of OOD sets: the folder names (``ood`` for the first when names repeat)."""
    names = [d.name or str(d) for d in dirs]
    if len(set(names)) < len(names) or "test" in names:
        names = ["ood"] + [f"ood{i}" for i in range(1, len(dirs))]
    return names


def evaluation_loader(files: list[Path], data_cfg: dict[str, Any], batch_size: int) -> DataLoader:
    """The evaluation loader of ``files`` with the checkpoint's point counts (:func:`scene_loader`, as the
    DataModule's test loaders; torch's global RNG draws the point subsets)."""
    return scene_loader(
        files,
        data_cfg.get("num_points", 20000),
        data_cfg.get("num_gt_points", 8192),
        batch_size,
        min_height=data_cfg.get("min_height"),
    )


def _run_info(run_dir: Path, cfg: dict[str, Any], objective: GraspObjective) -> dict[str, Any]:
    """encoder / loss / recon of the run: from its metrics.json when there, else from the stored config."""
    metrics = run_dir / "metrics.json"
    if metrics.is_file():
        try:
            c = json.loads(metrics.read_text()).get("config", {})
            if {"encoder", "loss", "recon"} <= set(c):
                return {k: c[k] for k in ("encoder", "loss", "recon")}
        except json.JSONDecodeError:
            pass
    target = str(cfg.get("encoder", {}).get("_target_", ""))
    encoder = ENCODER_NAMES.get(target.rsplit(".", 1)[-1], target)
    return {"encoder": encoder, "loss": objective.baseline, "recon": bool(cfg.get("recon"))}


def evaluate(
    ckpt: str | Path | None = None,
    run_dir: str | Path | None = None,
    data_dir: str | Path | None = None,
    ood_dir: str | Path | list[str | Path] | None = None,
    batch_size: int | None = None,
    out: str | Path | None = None,
    seed: int = 0,
    log_evidence_range: tuple[float, float] | None = None,
    stage_density: bool = True,
    direction_evidence: str = "flow",
) -> dict[str, Any]:
    """Evaluate ``ckpt`` (default ``<run_dir>/checkpoints/last.ckpt``); write and return ``eval.json``'s
    content.

    data_dir / ood_dir default to the checkpoint's ``data`` config (no OOD set: OOD fields null); ood_dir may
    be a list of directories (or one string of comma-separated ones);
    out defaults to ``<run_dir>/eval.json`` (run_dir: the checkpoint's run directory);
    log_evidence_range: ``(lo, hi)`` clamp of ``log m`` in nats instead of the checkpoint's (see the module
    docstring; needs a flow). stage_density: False evaluates a model with a stage density
    (:mod:`vmfcontact.nn.stage_density`) on its flow's evidence alone (an ablation; refused without one).
    direction_evidence: the evidence whose posterior is the evaluated direction of a model with a stage
    density (``VmfContact.set_direction_evidence``).
    """
    if ckpt is None and run_dir is None:
        raise ValueError("give ckpt=PATH or run_dir=DIR")
    if ckpt is None:
        ckpt = Path(run_dir) / "checkpoints" / "last.ckpt"
    ckpt = Path(ckpt)
    if run_dir is None:
        run_dir = ckpt.parent.parent if ckpt.parent.name == "checkpoints" else ckpt.parent
    run_dir = Path(run_dir)
    model, objective, cfg, step = load_checkpoint(ckpt)
    model.set_direction_evidence(direction_evidence)
    if log_evidence_range is not None:
        if model.flow is None:
            raise ValueError("log_evidence_range needs a model with a flow (loss=bayes)")
        model.flow.set_log_evidence_range(*log_evidence_range)
    if not stage_density:
        if model.stage_flow is None:
            raise ValueError("stage_density=false: the checkpoint has no stage density (model.stage_flow)")
        model.stage_flow = None
    data_cfg = dict(cfg.get("data", {}))
    data_dir = data_dir if data_dir is not None else data_cfg.get("data_dir")
    ood_dir = ood_dir if ood_dir is not None else data_cfg.get("ood_dir")
    if data_dir is None or not Path(data_dir).is_dir():
        raise FileNotFoundError(f"data directory {data_dir} does not exist (pass data_dir=DIR)")
    ood_dirs = [] if ood_dir is None else _as_list(ood_dir)
    for d in ood_dirs:
        if not Path(d).is_dir():
            raise FileNotFoundError(f"OOD directory {d} does not exist (pass ood_dir=DIR)")
    names = _set_names(ood_dirs)
    trained_for = gripper_from_config(cfg.get("gripper"), f"checkpoint {ckpt}: gripper")
    dm = SceneDataModule.of_run(
        data_cfg,
        data_dir,
        ood_dirs[0] if ood_dirs else None,
        gripper=trained_for,  # the scene files must be labelled for the checkpoint's gripper
    )
    dm.setup("test")
    bs = int(batch_size or data_cfg.get("batch_size", 8))
    out_path = Path(out) if out is not None else run_dir / "eval.json"

    result: dict[str, Any] = {
        "config": {
            **_run_info(run_dir, cfg, objective),
            "checkpoint": str(ckpt),
            "global_step": step,
            "data_dir": str(data_dir),
            "ood_dir": str(ood_dirs[0]) if ood_dirs else None,
            "ood_dirs": [str(d) for d in ood_dirs],
            "num_points": int(data_cfg.get("num_points", 20000)),
            "batch_size": bs,
            "seed": seed,
            "log_evidence_range": list(model.flow.log_evidence_range) if model.flow is not None else None,
            "stage_density": model.stage_flow is not None,
            "direction_evidence": direction_evidence,
        },
        "plots": {},
    }
    sets = {"test": dm.splits["test"]}
    for name, d in zip(names, ood_dirs):
        sets[name] = dm.splits["ood"] if d == ood_dirs[0] else sorted(Path(d).glob("scene_*.npz"))
    from matplotlib import pyplot as plt  # after the plot helpers chose the headless backend

    scores: dict[str, ContactScores] = {}
    vals_by: dict[str, dict[str, Any]] = {}
    for split, files in sets.items():
        # the point subsets of each cloud: a set's numbers do not depend on the others
        torch.manual_seed(seed)
        vals_by[split], curves, scores[split] = evaluate_split(
            model, objective, evaluation_loader(files, data_cfg, bs), progress=split
        )
        if curves and len(curves["al"]["curve"]) and not torch.isnan(curves["al"]["curve"]).all():
            tag = "ood" if split == (names[0] if names else None) else split
            png = out_path.parent / f"sparsification_{tag}.png"
            fig = plot_sparsification(
                curves, png, title=f"{split} sparsification", ylabel="angular error (deg)"
            )
            plt.close(fig)
            result["plots"][tag] = png.name
    first = names[0] if names else None
    result["test"], result["ood"] = vals_by["test"], (vals_by[first] if first else None)
    result["ood_sets"] = {
        n: {"dir": str(d), "metrics": vals_by[n], "ood_detection": _detection(scores["test"], scores[n])}
        for n, d in zip(names, ood_dirs)
    }
    null = {g: {"auroc": None, "aupr": None} for g in GROUPINGS}
    result["ood_detection"] = (
        result["ood_sets"][first]["ood_detection"] if first else {"score": "-log_evidence", **null}
    )
    if model.flow is not None and names:
        png = out_path.parent / "log_evidence.png"
        ood_ev = {n: -scores[n].grouped("epistemic")["per_contact"] for n in names}
        test_ev = -scores["test"].grouped("epistemic")["per_contact"]
        fig = plot_score_histogram(test_ev, ood_ev, png, title="log evidence of object contacts")
        plt.close(fig)
        result["plots"]["log_evidence"] = png.name
    atomic_write_json(out_path, result, indent=2, sort_keys=True)
    return result


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """CLI: ``python -m vmfcontact.evaluate ckpt=PATH|run_dir=DIR [data_dir= ood_dir=DIR[,DIR...] batch_size=
    out= seed= log_evidence_range=LO,HI stage_density=false direction_evidence=flow|combined]``."""
    a = parse_key_values(
        sys.argv[1:] if argv is None else argv,
        (
            "ckpt",
            "run_dir",
            "data_dir",
            "ood_dir",
            "batch_size",
            "out",
            "seed",
            "log_evidence_range",
            "stage_density",
            "direction_evidence",
        ),
    )
    try:
        clamp = None
        if "log_evidence_range" in a:
            parts = a["log_evidence_range"].strip("[]()").split(",")
            if len(parts) != 2:
                raise ValueError(f"log_evidence_range must be LO,HI, got {a['log_evidence_range']!r}")
            clamp = (float(parts[0]), float(parts[1]))
        use_stage = a.get("stage_density", "true").lower()
        if use_stage not in ("true", "false"):
            raise ValueError(f"stage_density must be true or false, got {a['stage_density']!r}")
        res = evaluate(
            a.get("ckpt"),
            a.get("run_dir"),
            a.get("data_dir"),
            a.get("ood_dir"),
            int(a["batch_size"]) if "batch_size" in a else None,
            a.get("out"),
            int(a.get("seed", 0)),
            clamp,
            use_stage == "true",
            a.get("direction_evidence", "flow"),
        )
    except (OSError, ValueError) as e:  # FileNotFoundError, PermissionError, CheckpointError, SceneFileError
        raise SystemExit(f"[vmfcontact.evaluate] error: {e}") from e
    c = res["config"]
    print(
        f"[vmfcontact.evaluate] {c['encoder']} loss={c['loss']} recon={c['recon']} (step {c['global_step']})"
    )
    for split in ("test", "ood"):
        if res[split]:
            print(
                f"  {split}: "
                + ", ".join(f"{k}={v:.4g}" for k, v in res[split].items() if isinstance(v, float))
            )
    for line in ood_summary(res):
        print(f"  {line}")
    return res


def ood_summary(
    result: dict[str, Any], scores: tuple[str, ...] = ("epistemic", "aleatoric", "total")
) -> list[str]:
    """One line per OOD set and score of an :func:`evaluate` result: its AUROC per contact, object and
    scene."""
    lines = []
    for name, st in result["ood_sets"].items():
        det = st["ood_detection"]
        for score in scores:
            d = det if score == "epistemic" else det[score]
            cells = [f"{g[4:]} {d[g]['auroc']:.3f}" for g in GROUPINGS if d[g].get("auroc") is not None]
            if cells:
                lines.append(f"OOD AUROC ({name}, {score}): " + ", ".join(cells))
    return lines


if __name__ == "__main__":
    main()
