"""Evaluate a trained checkpoint on the in-distribution test split and the OOD set -> ``eval.json``.

    python -m vmfcontact.evaluate run_dir=outputs/pointnext_bayes_recontrue/2026-01-01_00-00-00
    python -m vmfcontact.evaluate ckpt=PATH/checkpoints/last.ckpt [data_dir=...] [ood_dir=...] [batch_size=8] [out=...]

What it reports (per split ``test`` and ``ood``; the same keys as ``metrics.json``, computed by the training
module's own metric code, :class:`vmfcontact.lit.module.EvalMetrics`): ``one_minus_cos`` and
``angle_deg`` of the predicted baseline (``GraspOutput.direction``) on contacts matched to a ground-truth
grasp (``objective.targets``), AUSC/AUSE in degrees ranked by aleatoric (``-kappa``), epistemic
(``-log_evidence``) and total (``-posterior_kappa``) uncertainty, ``score_ap``, ``width_mae`` (m) and the
mean ``log_evidence``. ``ood_detection``: AUROC and AUPR of the epistemic score ``-log m`` separating OOD
(positive) from test scenes, per contact (contacts on object points only) and per scene (``-`` the mean
log-evidence of the scene's object contacts). Without a flow (cosine, NLL) the epistemic, total and OOD
fields are null. Sparsification curves go to ``sparsification_<split>.png`` beside ``eval.json``.

The test split is the one :class:`SceneDataModule` makes from ``data_dir`` with the checkpoint's stored
``split_seed`` and fractions; evaluation uses no rotation or jitter and a fixed seed for point sampling.
"""

from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path
from typing import Any

import torch
from omegaconf import OmegaConf
from torch import Tensor
from torch.utils.data import DataLoader
from torchmetrics.classification import BinaryAUROC, BinaryAveragePrecision

from vmfcontact.cli import parse_key_values
from vmfcontact.data.datamodule import SceneDataModule, SceneDataset, collate_scenes
from vmfcontact.lit.module import EvalMetrics
from vmfcontact.metrics import plot_sparsification
from vmfcontact.nn.model import VmfContact
from vmfcontact.objective import GraspObjective
from vmfcontact.train import build_model

__all__ = ["load_checkpoint", "evaluate_split", "ood_detection", "evaluate", "main", "ENCODER_NAMES", "METRIC_KEYS"]

# encoder class -> the config option name used in run directories and Table I
ENCODER_NAMES = {"PointNet2Encoder": "pointnet2", "PointNeXtEncoder": "pointnext", "SPoTrEncoder": "spotr"}
# every per-split key eval.json carries (null where it does not apply)
METRIC_KEYS = ("one_minus_cos", "angle_deg", "ausc_al", "ause_al", "ausc_ep", "ause_ep", "ausc_total", "ause_total",
               "score_ap", "width_mae", "log_evidence")  # fmt: skip


def _finite_or_none(v: Any) -> Any:
    return None if isinstance(v, float) and not math.isfinite(v) else v


def load_checkpoint(path: str | Path) -> tuple[VmfContact, GraspObjective, dict[str, Any], int]:
    """The model (eval mode, CPU), objective, composed config and global step stored in a Lightning checkpoint.

    Raises FileNotFoundError / ValueError naming ``path`` when it is missing, unreadable, unsafe (a pickled
    object, a ``_target_`` outside :data:`vmfcontact.checkpoint.MODEL_TARGETS`) or not a vmfcontact checkpoint.
    """
    from vmfcontact.checkpoint import check_model_config, read_checkpoint

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {path} does not exist")
    ckpt = read_checkpoint(path)  # weights_only: a pickled object is refused, never constructed
    if "vmfcontact_config" not in ckpt or "state_dict" not in ckpt:
        raise ValueError(f"checkpoint {path} has no 'vmfcontact_config'/'state_dict' (not written by vmfcontact.train)")
    cfg = ckpt["vmfcontact_config"]
    check_model_config(cfg, path)  # only this package's model classes are instantiated
    try:
        model, objective = build_model(OmegaConf.create(cfg))
    except Exception as e:  # a stored config of another version: wrong or missing arguments
        raise ValueError(f"checkpoint {path}: its stored config does not build a model: {type(e).__name__}: {str(e)[:200]}") from e
    state = {k[len("model.") :]: v for k, v in ckpt["state_dict"].items() if k.startswith("model.")}
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as e:
        lines = [ln.strip() for ln in str(e).splitlines()[1:] if ln.strip()] or [str(e)]
        more = f" ... ({len(lines) - 3} more)" if len(lines) > 3 else ""
        raise ValueError(f"checkpoint {path}: weights do not match its config (a checkpoint of another config?): "
                         + "; ".join(lines[:3]) + more) from e
    model.eval()
    return model, objective, cfg, int(ckpt.get("global_step", -1))


@torch.no_grad()
def evaluate_split(
    model: VmfContact, objective: GraspObjective, loader: DataLoader
) -> tuple[dict[str, float | None], dict[str, dict[str, Tensor]], Tensor, Tensor]:
    """Metrics of one set of scenes.

    Returns (metrics by :data:`METRIC_KEYS` plus ``num_scenes`` and ``num_matched``; None where undefined, e.g.
    errors and ``score_ap`` without matched contacts; sparsification curves by kind, per-contact log-evidence of
    contacts on object points ``(M,)``, per-scene mean log-evidence ``(S,)``); the last two are empty without a flow.
    """
    with_flow = model.flow is not None
    metrics = EvalMetrics(with_flow, None)
    contact_ev: list[Tensor] = []
    scene_ev: list[Tensor] = []
    num_scenes = num_matched = 0
    for batch in loader:
        out = model(batch["points"], batch["normals"])
        t = objective.targets(out, batch)
        metrics.update(out, t, objective.score_target(t))
        num_scenes += len(batch["points"])
        num_matched += int(t.matched.sum())
        if with_flow:
            on_object = torch.gather(batch["point_object_ids"], 1, out.index) >= 0  # (B, N')
            for ev, obj in zip(out.log_evidence, on_object):
                sel = ev[obj] if obj.any() else ev  # a scene with no object contact: all of them
                contact_ev.append(ev[obj])
                scene_ev.append(sel.mean().reshape(1))
    vals, curves = metrics.compute()
    res: dict[str, float | None] = {k: _finite_or_none(vals.get(k)) for k in METRIC_KEYS}
    res["num_scenes"], res["num_matched"] = num_scenes, num_matched
    cat = lambda xs: torch.cat(xs) if xs else torch.zeros(0)  # noqa: E731
    return res, curves, cat(contact_ev), cat(scene_ev)


def ood_detection(id_score: Tensor, ood_score: Tensor) -> dict[str, float | int | None]:
    """AUROC and AUPR (average precision) of a score separating OOD (positive) from ID samples (1-D each).

    Higher score = more likely OOD. Null when either set is empty.
    """
    res: dict[str, float | int | None] = {"auroc": None, "aupr": None, "num_id": len(id_score), "num_ood": len(ood_score)}
    if len(id_score) == 0 or len(ood_score) == 0:
        return res
    score = torch.cat([id_score, ood_score]).float()
    label = torch.cat([torch.zeros(len(id_score)), torch.ones(len(ood_score))]).long()
    res["auroc"] = float(BinaryAUROC()(score, label))
    res["aupr"] = float(BinaryAveragePrecision()(score, label))
    return res


def _atomic_json(path: Path, obj: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2, sort_keys=True))
    os.replace(tmp, path)


def _loader(files: list[Path], data_cfg: dict[str, Any], batch_size: int) -> DataLoader:
    ds = SceneDataset(files, data_cfg.get("num_points", 20000), data_cfg.get("num_gt_points", 8192), rotate=False, jitter=0.0,
                      min_height=data_cfg.get("min_height"))
    return DataLoader(ds, batch_size=batch_size, shuffle=False, num_workers=0, collate_fn=collate_scenes)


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
    ood_dir: str | Path | None = None,
    batch_size: int | None = None,
    out: str | Path | None = None,
    seed: int = 0,
) -> dict[str, Any]:
    """Evaluate ``ckpt`` (default ``<run_dir>/checkpoints/last.ckpt``); write and return ``eval.json``'s content.

    data_dir / ood_dir default to the checkpoint's ``data`` config (no OOD set: OOD fields null);
    out defaults to ``<run_dir>/eval.json`` (run_dir: the checkpoint's run directory).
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
    data_cfg = dict(cfg.get("data", {}))
    data_dir = data_dir if data_dir is not None else data_cfg.get("data_dir")
    ood_dir = ood_dir if ood_dir is not None else data_cfg.get("ood_dir")
    if data_dir is None or not Path(data_dir).is_dir():
        raise FileNotFoundError(f"data directory {data_dir} does not exist (pass data_dir=DIR)")
    if ood_dir is not None and not Path(ood_dir).is_dir():
        raise FileNotFoundError(f"OOD directory {ood_dir} does not exist (pass ood_dir=DIR)")
    dm = SceneDataModule(str(data_dir), str(ood_dir) if ood_dir else None,
                         val_fraction=data_cfg.get("val_fraction", 0.1), test_fraction=data_cfg.get("test_fraction", 0.1),
                         split_seed=data_cfg.get("split_seed", 0))  # fmt: skip
    dm.setup("test")
    bs = int(batch_size or data_cfg.get("batch_size", 8))
    out_path = Path(out) if out is not None else run_dir / "eval.json"

    torch.manual_seed(seed)  # the point subsets of each cloud
    result: dict[str, Any] = {
        "config": {**_run_info(run_dir, cfg, objective), "checkpoint": str(ckpt), "global_step": step,
                   "data_dir": str(data_dir), "ood_dir": str(ood_dir) if ood_dir else None,
                   "num_points": int(data_cfg.get("num_points", 20000)), "batch_size": bs, "seed": seed},
        "plots": {},
    }  # fmt: skip
    evidence: dict[str, tuple[Tensor, Tensor]] = {}
    for split in ("test", "ood"):
        if split not in dm.splits:
            result[split] = None
            continue
        vals, curves, contact_ev, scene_ev = evaluate_split(model, objective, _loader(dm.splits[split], data_cfg, bs))
        result[split] = vals
        evidence[split] = (contact_ev, scene_ev)
        if curves and len(curves["al"]["curve"]) and not torch.isnan(curves["al"]["curve"]).all():
            png = out_path.parent / f"sparsification_{split}.png"
            fig = plot_sparsification(curves, png, title=f"{split} sparsification", ylabel="angular error (deg)")
            import matplotlib.pyplot as plt

            plt.close(fig)
            result["plots"][split] = png.name
    null = {"auroc": None, "aupr": None}
    if model.flow is not None and "test" in evidence and "ood" in evidence:
        (id_c, id_s), (ood_c, ood_s) = evidence["test"], evidence["ood"]
        per_contact, per_scene = ood_detection(-id_c, -ood_c), ood_detection(-id_s, -ood_s)
        result["ood_detection"] = {"score": "-log_evidence", "per_contact": per_contact, "per_scene": per_scene}
    else:
        result["ood_detection"] = {"score": "-log_evidence", "per_contact": dict(null), "per_scene": dict(null)}
    _atomic_json(out_path, result)
    return result


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """CLI: ``python -m vmfcontact.evaluate ckpt=PATH|run_dir=DIR [data_dir= ood_dir= batch_size= out= seed=]``."""
    a = parse_key_values(sys.argv[1:] if argv is None else argv, ("ckpt", "run_dir", "data_dir", "ood_dir", "batch_size", "out", "seed"))
    try:
        res = evaluate(a.get("ckpt"), a.get("run_dir"), a.get("data_dir"), a.get("ood_dir"),
                       int(a["batch_size"]) if "batch_size" in a else None, a.get("out"), int(a.get("seed", 0)))  # fmt: skip
    except (OSError, ValueError) as e:  # FileNotFoundError, PermissionError, CheckpointError, SceneFileError
        raise SystemExit(f"[vmfcontact.evaluate] error: {e}") from e
    c = res["config"]
    print(f"[vmfcontact.evaluate] {c['encoder']} loss={c['loss']} recon={c['recon']} (step {c['global_step']})")
    for split in ("test", "ood"):
        if res[split]:
            print(f"  {split}: " + ", ".join(f"{k}={v:.4g}" for k, v in res[split].items() if isinstance(v, float)))
    for kind in ("per_contact", "per_scene"):
        d = res["ood_detection"][kind]
        if d.get("auroc") is not None:
            print(f"  OOD {kind}: AUROC={d['auroc']:.3f} AUPR={d['aupr']:.3f}")
    return res


if __name__ == "__main__":
    main()
