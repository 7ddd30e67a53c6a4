"""The paper's Table II in simulation: grasp success and clearing rates of the conditions, ID and OOD.

    python benchmarks/table2.py                                  # train (if needed) and run everything
    python benchmarks/table2.py --rounds 40 --objects-per-round 5 --out results/table2

Conditions (as in the paper; PointNeXt + Bayesian loss, grasp drawn at random among the 10 best):
  none                  model trained without reconstruction, grasps ranked by score P(c)
  none + unc            the same model, the 50 best-scoring grasps ranked by total certainty (most certain
                        first; the clear CLI's sort=certainty)
  none, stage 2         the same model with a stage-2 density fitted afterwards (``vmfcontact.fit_density``,
                        its default certainty budget: the evidence that flags unfamiliar meshes), by score
                        (the clear CLI's ``direction_evidence=flow``: the grasps of "none", only their
                        certainties change; until stop 41 the full posterior's, ``combined``)
  none + unc, stage 2   that model ranked by total certainty
  recon                 model trained with reconstruction, ranked by score
  recon + unc           the recon model, ranked by total certainty within the 50 best-scoring grasps
  recon, stage 2        the recon model with its own fitted stage-2 density, by score
  recon + unc, stage 2  that model ranked by total certainty
on an in-distribution object set (``everyday``, the training objects) and an out-of-distribution one
(``blobs``), plus two reference policies that bound the benchmark: ``oracle`` (ground-truth grasps of the
live scene) and ``random``. Every condition sees the same scenes (round r depends only on (seed, r)).

The two models are trained by ``train.py experiment=table2 recon=false|true`` into ``<runs>/recon_<r>``
unless their ``metrics.json`` exists (an interrupted training resumes from its last checkpoint); the stage-2
densities go to ``<runs>/recon_<r>/checkpoints/stage2q.ckpt`` unless it exists; every clearing run writes
``<out>/clear_<condition>_<set>.json`` and is skipped when that file exists, so the script resumes where it
stopped (a stored run of another protocol or options stops it instead,
naming the difference). The table goes to ``<out>/table.md`` and ``<out>/table.json``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

from vmfcontact.clear import stored_or_run
from vmfcontact.metrics import wilson_interval

ROOT = Path(__file__).resolve().parents[1]
CONDITIONS = {  # name: (recon, with the stage-2 density, clear.py overrides)
    "none": ("false", False, ["sort=score"]),
    "none + unc": ("false", False, ["sort=certainty"]),  # the 50 best-scoring grasps (conf/clear.yaml pool)
    "none, stage 2": ("false", True, ["sort=score"]),  # the grasps of "none" (direction_evidence=flow)
    "none + unc, stage 2": ("false", True, ["sort=certainty"]),
    "recon": ("true", False, ["sort=score"]),
    "recon + unc": ("true", False, ["sort=certainty"]),
    "recon, stage 2": ("true", True, ["sort=score"]),
    "recon + unc, stage 2": ("true", True, ["sort=certainty"]),
}
FIT = ["steps=2000", "train_files=80"]  # fit_density's options (its default quantile: the certainty budget)
SETS = {"ID": "everyday", "OOD": "blobs"}


def train(runs: Path, recon: str, extra: list[str], experiment: str = "table2") -> Path:
    """Train (or resume) the ``experiment`` preset's model; returns its checkpoint."""
    run_dir = runs / f"recon_{recon}"
    if not (run_dir / "metrics.json").exists():
        cmd = [
            sys.executable,
            "train.py",
            f"experiment={experiment}",
            f"recon={recon}",
            f"hydra.run.dir={run_dir}",
            "ckpt_path=last",
            *extra,
        ]
        print("[table2] " + " ".join(cmd[1:]), flush=True)
        subprocess.run(cmd, check=True, cwd=ROOT)
    return run_dir / "checkpoints" / "last.ckpt"


def fit_stage2(ckpt: Path) -> Path:
    """The checkpoint plus a stage-2 density (``vmfcontact.fit_density``), fitted unless it exists."""
    out = ckpt.with_name("stage2q.ckpt")
    if not out.exists():
        cmd = [sys.executable, "-m", "vmfcontact.fit_density", f"ckpt={ckpt}", *FIT, f"out={out}"]
        print("[table2] " + " ".join(cmd[1:]), flush=True)
        subprocess.run(cmd, check=True, cwd=ROOT)
    return out


def clear(out: Path, name: str, objects: str, args: argparse.Namespace, policy: list[str]) -> dict:
    """One clearing run (its stored JSON when that is current), with the clear CLI's default camera: that of
    the table2 training data (experiment=table2 has experiment=cpu's data, conf/sim/default.yaml)."""
    path = out / f"clear_{name.replace(' + ', '_').replace(', ', '_').replace(' ', '_')}_{objects}.json"
    overrides = [
        *policy,
        f"objects={objects}",
        f"layout={args.layout}",
        f"rounds={args.rounds}",
        f"objects_per_round={args.objects_per_round}",
        f"seed={args.seed}",
        f"top_k={args.top_k}",
        f"min_score={args.min_score}",
        f"out={path}",
        "progress=false",
    ]
    return stored_or_run(path, overrides, "table2", cwd=ROOT)  # a stored run only when it is current


def _pct(r: dict, key: str) -> str:
    if r.get(key) is None:
        return "/"
    k, n = (r["successes"], r["attempts"]) if key == "success_rate" else (r["cleared"], r["placed"])
    lo, hi = wilson_interval(k, n)
    return f"{100 * r[key]:.1f} ({max(0.0, 100 * lo):.0f}-{min(100.0, 100 * hi):.0f})"


def table(rows: dict[str, dict[str, dict]]) -> str:
    """The paper's layout: condition | success ID, OOD | clearing ID, OOD (percent)."""
    lines = [
        "| Condition | Success ID % | Success OOD % | Clearing ID % | Clearing OOD % | attempts ID / OOD |",
        "|---|---|---|---|---|---|",
    ]
    for name, r in rows.items():
        lines.append(
            f"| {name} | {_pct(r['ID'], 'success_rate')} | {_pct(r['OOD'], 'success_rate')} | "
            f"{_pct(r['ID'], 'clearing_rate')} | {_pct(r['OOD'], 'clearing_rate')} | "
            f"{r['ID']['attempts']} / {r['OOD']['attempts']} |"
        )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=10)
    ap.add_argument("--objects-per-round", type=int, default=5)
    ap.add_argument("--layout", default="pile", choices=["pile", "packed"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--top-k", type=int, default=10)
    ap.add_argument("--min-score", type=float, default=0.0, help="the paper ranks without a score threshold")
    ap.add_argument("--out", type=Path, default=ROOT / "results/table2")
    ap.add_argument("--runs", type=Path, default=ROOT / "results/table2_runs")
    ap.add_argument(
        "--experiment",
        default="table2",
        help="the training preset of both models (cpu_paper: the paper's uncertainty configuration; pass its "
        "step counts and folding=small with --train-override for the table2 scale)",
    )
    ap.add_argument(
        "--train-override", action="append", default=[], help="extra train.py overrides (repeatable)"
    )
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)

    ckpts = {r: train(args.runs, r, args.train_override, args.experiment) for r in ("false", "true")}
    rows: dict[str, dict[str, dict]] = {}
    for name, (recon, stage2, overrides) in CONDITIONS.items():
        ckpt = fit_stage2(ckpts[recon]) if stage2 else ckpts[recon]
        policy = [f"ckpt={ckpt}", *overrides]
        rows[name] = {k: clear(args.out, name, s, args, policy) for k, s in SETS.items()}
    for ref in ("oracle", "random"):
        rows[f"({ref})"] = {k: clear(args.out, ref, s, args, [f"policy={ref}"]) for k, s in SETS.items()}

    text = table(rows)
    head = (
        f"Simulated Table II: {args.rounds} rounds x {args.objects_per_round} objects ({args.layout}), seed "
        f"{args.seed}, "
        f"grasp drawn among the {args.top_k} best (min score {args.min_score}); ID = everyday, OOD = blobs; "
        "rates in %, 95% Wilson intervals in brackets."
    )
    (args.out / "table.md").write_text(head + "\n\n" + text + "\n")
    summary = {
        name: {
            k: {
                m: r[k][m]
                for m in ("success_rate", "clearing_rate", "attempts", "successes", "placed", "outcomes")
            }
            for k in SETS
        }
        for name, r in rows.items()
    }
    (args.out / "table.json").write_text(
        json.dumps({"args": {k: str(v) for k, v in vars(args).items()}, "rows": summary}, indent=2)
    )
    print("\n" + head + "\n\n" + text)


if __name__ == "__main__":
    main()
