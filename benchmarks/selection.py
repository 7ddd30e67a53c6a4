"""Which ranking picks the better grasp? A paired selection benchmark on the first view of fresh piles.

For each of ``--scenes`` piles (clearing round r's pile for r < scenes, ``--seed``: the same piles, views and
predictions as the first attempt of ``vmfcontact.clear``'s rounds), the model predicts once; then every grasp
that any ranking below could pick (the ``--pool`` best by score plus each ranking's own ``--top-k``) is
executed alone in that same pile (``vmfcontact.sim.clearing.trial_grasps``: the pile is restored after each).
A ranking's success on a pile is the mean outcome of its top-k: the clear CLI draws one of them uniformly,
so this is that draw's exact chance, without the draw's noise. Every ranking is scored on the same piles and
the same predictions, so their difference is a paired one, with a far narrower interval than the
difference of two clearing runs (whose rounds part ways after the first attempt).

Rankings (``vmfcontact.grasp.Grasps``): ``score``; ``certainty`` (total, within the pool: the clear CLI's
``sort=certainty``); ``expected`` (score x P(error < 15 deg)); ``kappa`` and ``evidence`` (each uncertainty
alone, within the pool); ``score|certain`` (by score among the pool's grasps with at least its median
certainty: a certainty threshold set per view). Without a flow the evidence is NaN (the ``evidence``
ranking keeps the score pool's order) and the certainty is the likelihood's alone.

The model, its predictor's options and the protocol are the clear CLI's (``vmfcontact.clear.prepare``),
with ``--extra`` clear overrides; the JSON records them with the piles, and a run resumes only into a JSON
made with the same ones.

Also printed, per ranking key: its AUROC for telling held from failed grasps within a pile (mean over piles
with both outcomes): what a key can add to the score at all.

    .venv/bin/python benchmarks/selection.py --ckpt results/cpu_runs/cpu/checkpoints/last.ckpt \\
        --objects everyday blobs --scenes 40 --out results/selection/cpu.json     # resumable

Two models on the same piles: ``--compare A.json B.json`` reads two such runs (the same seed, simulation, pool
and top-k; the checkpoints, clear options and protocol may differ) and prints, per object set and ranking,
each model's success and B minus A, paired over the piles both hold. Two 40-round clearing runs cannot do
that: a change in a few grasps re-draws the rest of each round.

    .venv/bin/python benchmarks/selection.py --compare results/selection/A.json results/selection/B.json

Cost: ~55 grasps per pile at ~0.2 s each, ~15 s per pile on one core.
"""

from __future__ import annotations

import argparse
import json
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from torchmetrics.functional.classification import binary_auroc

from vmfcontact.grasp import Grasps
from vmfcontact.io import atomic_write_json


def _pool(g: Grasps, pool: int) -> np.ndarray:
    """Indices of the ``pool`` best grasps by score, best first."""
    return g.order("score")[:pool]


def _within_pool(key: Callable[[Grasps], np.ndarray]) -> Callable[[Grasps, int], np.ndarray]:
    """A ranking of the score pool by ``key`` (descending; ties keep the score order)."""

    def rank(g: Grasps, pool: int) -> np.ndarray:
        idx = _pool(g, pool)
        return idx[np.argsort(-key(g[idx]), kind="stable")]

    return rank


def _score_if_certain(g: Grasps, pool: int) -> np.ndarray:
    """The pool's more certain half by score: the clear CLI's ``certain_fraction=0.5``."""
    idx = _pool(g, pool)
    if not np.isfinite(g.certainty[idx]).all():  # a model without a flow: no such ranking
        return idx[:0]
    keep = idx[g[idx].is_most_certain(0.5)]
    return keep[g[keep].order("score")]


# name: (grasps, pool) -> indices best first; score, certainty and expected as ModelPolicy ranks them
RANKINGS: dict[str, Callable[[Grasps, int], np.ndarray]] = {
    "score": lambda g, pool: g.order("score"),
    "certainty": _within_pool(lambda g: g.certainty),
    "expected": lambda g, pool: g.order("expected"),
    "kappa": _within_pool(lambda g: g.kappa),
    "evidence": _within_pool(lambda g: g.log_evidence),
    "score|certain": _score_if_certain,
}


KEYS: dict[str, Callable[[Grasps], np.ndarray]] = {
    "score": lambda g: g.scores,
    "certainty": lambda g: g.certainty,
    "kappa": lambda g: g.kappa,
    "evidence": lambda g: g.log_evidence,
    "expected": lambda g: g.expected_success,
}


def pile_record(predictor, objects, cfg, seed: int, index: int, pool: int, top_k: int) -> dict:
    """One pile: the first view's grasps that a ranking could pick, their keys and trial outcomes."""
    from vmfcontact.clear import ModelPolicy
    from vmfcontact.sim.camera import intrinsics, quiet_stdout
    from vmfcontact.sim.clearing import Observation, open_round, trial_grasps
    from vmfcontact.sim.pipeline import observe

    scene, rng_view, rng_policy = open_round(objects, cfg, seed, index)
    try:
        sim = cfg.round_sim()
        cam_pose, pts, normals, ids = observe(scene, sim, intrinsics(sim.camera), rng_view, scene.egl)
        obs = Observation(pts, normals, ids, cam_pose, scene)
        # the clear CLI's first prediction of this round (every grasp: the rankings here take their pools)
        g = ModelPolicy(predictor, "score").candidates(obs, rng_policy)
        if g is None or len(g) == 0:
            return {"index": index, "grasps": 0}
        needed = set(_pool(g, pool).tolist())
        for rank in RANKINGS.values():
            needed |= set(rank(g, pool)[:top_k].tolist())
        idx = np.array(sorted(needed))
        outcomes = trial_grasps(scene, g[idx], cfg)
    finally:
        with quiet_stdout():
            scene.close()
    sub = g[idx]
    rec = {"index": index, "grasps": len(g), "candidates": idx.tolist(), "outcomes": outcomes}
    rec["rank"] = {name: rank(g, pool)[:top_k].tolist() for name, rank in RANKINGS.items()}
    rec["keys"] = {k: [None if not np.isfinite(v) else float(v) for v in f(sub)] for k, f in KEYS.items()}
    return rec


def rule_success(rec: dict, rule: str, top_k: int) -> float:
    """A pile's chance of success under ``rule``: the mean outcome of its top-k (0 without a grasp)."""
    if rec["grasps"] == 0:
        return 0.0
    held = dict(zip(rec["candidates"], (o == "held" for o in rec["outcomes"])))
    top = rec["rank"][rule][:top_k]
    return float(np.mean([held[i] for i in top])) if top else 0.0


def bootstrap(x: np.ndarray, n: int = 4000, seed: int = 0) -> tuple[float, float]:
    """95% percentile bootstrap interval of the mean of ``x`` (piles resampled)."""
    rng = np.random.default_rng(seed)
    means = x[rng.integers(len(x), size=(n, len(x)))].mean(1)
    return float(np.quantile(means, 0.025)), float(np.quantile(means, 0.975))


def within_pile_auroc(recs: list[dict], key: str) -> tuple[float, int]:
    """Mean over piles (with both outcomes and finite keys) of the AUROC of ``key`` for held vs failed."""
    vals = []
    for r in recs:
        if r["grasps"] == 0:
            continue
        y = np.array([o == "held" for o in r["outcomes"]])
        s = np.array([np.nan if v is None else v for v in r["keys"][key]], dtype=float)
        if y.all() or not y.any() or not np.isfinite(s).all():
            continue
        vals.append(float(binary_auroc(torch.as_tensor(s), torch.as_tensor(y).long())))
    return (float(np.mean(vals)) if vals else float("nan")), len(vals)


def report(results: dict, top_k: int) -> str:
    """Per object set: each ranking's success drawing among its best ``top_k`` (the clear CLI's rule), its
    best 3 and its best 1, each beside its paired difference from the score ranking (bootstrap over piles);
    then each key's within-pile AUROC."""
    lines = []
    ks = sorted({top_k, min(3, top_k), 1}, reverse=True)
    for objects, recs in results["piles"].items():
        recs = sorted(recs.values(), key=lambda r: r["index"])
        n = np.array([r["grasps"] for r in recs])
        lines += [
            f"### {objects}: {len(recs)} piles, first view; grasps per pile after the collision check: "
            f"median {np.median(n):.0f}, {100 * np.mean(n <= top_k):.0f}% of piles with <= {top_k}",
            "",
            "| ranking | " + " | ".join(f"top {k} % (95% CI) | minus score (paired CI)" for k in ks) + " |",
            "|---|" + "---|---|" * len(ks),
        ]
        for rule in RANKINGS:
            cells = []
            for k in ks:
                base = np.array([rule_success(r, "score", k) for r in recs])
                x = np.array([rule_success(r, rule, k) for r in recs])
                lo, hi = bootstrap(x)
                dlo, dhi = bootstrap(x - base)
                cells.append(f"{100 * x.mean():.1f} ({100 * lo:.0f}-{100 * hi:.0f})")
                d = 100 * (x - base).mean()
                cells.append("" if rule == "score" else f"{d:+.1f} ({100 * dlo:+.1f} to {100 * dhi:+.1f})")
            lines.append(f"| {rule} | " + " | ".join(cells) + " |")
        lines += ["", "| key | within-pile AUROC held vs failed | piles |", "|---|---|---|"]
        for key in KEYS:
            a, k = within_pile_auroc(recs, key)
            lines.append(f"| {key} | {a:.3f} | {k} |")
        lines.append("")
    return "\n".join(lines)


# what may differ between two runs compared pile by pile: the model, its clear options and the execution; the
# seed and the simulation make the piles, pool and top-k the rule
MAY_DIFFER = ("ckpt", "extra", "options", "protocol")


def compare(a: dict, b: dict, top_k: int | None = None, names: tuple[str, str] = ("A", "B")) -> str:
    """Two selection runs (their JSON dicts) on the same piles: per object set both hold and per ranking, each
    run's success drawing among its best ``top_k`` (default: the runs' own) and B minus A, paired over the
    piles both hold (bootstrap over piles). Runs of other piles or another rule (any setting but
    :data:`MAY_DIFFER`) raise ``ValueError`` naming the first difference."""
    sa, sb = a.get("settings") or {}, b.get("settings") or {}
    for k in sorted(set(sa) | set(sb)):
        if k not in MAY_DIFFER and sa.get(k) != sb.get(k):
            raise ValueError(
                f"the runs differ in {k} ({sa.get(k)} / {sb.get(k)}): not the same piles and rule"
            )
    k_top = int(top_k or sa["top_k"])
    if not 1 <= k_top <= int(sa["top_k"]):
        raise ValueError(
            f"top_k must be in [1, {sa['top_k']}] (the runs stored each ranking's best {sa['top_k']})"
        )
    lines = [f"A = {names[0]} ({sa.get('ckpt')} {sa.get('extra') or ''}), "
             f"B = {names[1]} ({sb.get('ckpt')} {sb.get('extra') or ''}); top {k_top}", ""]  # fmt: skip
    for objects in [o for o in a["piles"] if o in b["piles"]]:
        common = sorted(set(a["piles"][objects]) & set(b["piles"][objects]), key=int)
        if not common:
            continue
        ra = [a["piles"][objects][i] for i in common]
        rb = [b["piles"][objects][i] for i in common]
        lines += [
            f"### {objects}: {len(common)} piles in both",
            "",
            "| ranking | A % (95% CI) | B % (95% CI) | B minus A (paired CI) |",
            "|---|---|---|---|",
        ]
        for rule in RANKINGS:
            x = np.array([rule_success(r, rule, k_top) for r in ra])
            y = np.array([rule_success(r, rule, k_top) for r in rb])
            (alo, ahi), (blo, bhi), (dlo, dhi) = bootstrap(x), bootstrap(y), bootstrap(y - x)
            lines.append(
                f"| {rule} | {100 * x.mean():.1f} ({100 * alo:.0f}-{100 * ahi:.0f}) | "
                f"{100 * y.mean():.1f} ({100 * blo:.0f}-{100 * bhi:.0f}) | "
                f"{100 * (y - x).mean():+.1f} ({100 * dlo:+.1f} to {100 * dhi:+.1f}) |"
            )
        lines.append("")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ckpt", help="the checkpoint (required unless --compare)")
    ap.add_argument(
        "--compare", nargs=2, metavar=("A.json", "B.json"), help="two runs' JSONs: B minus A, paired by pile"
    )
    ap.add_argument("--objects", nargs="+", default=["everyday", "blobs"], help="conf/objects/<name>.yaml")
    ap.add_argument("--scenes", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0, help="the clear CLI's seed: pile r is its round r")
    ap.add_argument("--pool", type=int, default=50, help="the clear CLI's pool")
    ap.add_argument(
        "--top-k",
        type=int,
        default=None,
        help="the clear CLI's top_k (default 10; with --compare the runs' own)",
    )
    ap.add_argument("--out", default=None, help="JSON with every pile's trials (resumed when it exists)")
    ap.add_argument(
        "--extra", action="append", default=[], help="a clear override, e.g. width_offset=0.01 (repeatable)"
    )
    args = ap.parse_args()
    if args.compare:
        runs = []
        for f in args.compare:
            try:
                runs.append(json.loads(Path(f).read_text()))
            except (OSError, json.JSONDecodeError) as e:
                raise SystemExit(f"--compare: cannot read {f}: {e}") from None
        try:
            print(compare(*runs, top_k=args.top_k, names=tuple(args.compare)))
        except (ValueError, KeyError) as e:
            raise SystemExit(f"--compare: {e}") from None
        return
    if not args.ckpt:
        raise SystemExit("--ckpt is required (or --compare A.json B.json)")
    args.top_k = 10 if args.top_k is None else args.top_k
    if args.scenes < 1 or args.pool < args.top_k or args.top_k < 1:
        raise SystemExit("need --scenes >= 1 and --pool >= --top-k >= 1")

    from dataclasses import asdict

    from vmfcontact.clear import OPTIONS_RECORDED, compose_config, prepare

    torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "1")))

    def setup(name: str) -> tuple:
        """The clear CLI's model, objects and protocol for ``objects=name`` (with ``--extra``)."""
        cfg = compose_config([f"ckpt={args.ckpt}", f"objects={name}", f"pool={args.pool}", *args.extra])
        policy, objects, protocol = prepare(cfg)
        return cfg, policy.predictor, objects, protocol

    cfg, _, _, protocol = setup(args.objects[0])
    settings = {
        "ckpt": args.ckpt, "seed": args.seed, "pool": args.pool, "top_k": args.top_k,
        "protocol": {k: v for k, v in asdict(protocol).items() if k not in ("sim", "gripper")},
        "sim": protocol.round_sim().to_dict(), "options": {k: cfg.get(k) for k in OPTIONS_RECORDED},
        "extra": args.extra,
    }  # fmt: skip
    settings = json.loads(json.dumps(settings))  # as the JSON holds it
    results = {"settings": settings, "piles": {}}
    if args.out and Path(args.out).exists():
        old = json.loads(Path(args.out).read_text())
        was = old.get("settings") or {}
        differ = [k for k in settings if was.get(k) != settings[k]]
        if differ:
            k = differ[0]
            raise SystemExit(
                f"{args.out} holds another run ({k}: {was.get(k)} there, {settings[k]} now); give another "
                "--out (nothing was changed)"
            )
        results = old
    for name in args.objects:
        _, predictor, objects, protocol = setup(name)
        done = results["piles"].setdefault(name, {})
        for r in range(args.scenes):
            if str(r) in done:
                continue
            rec = pile_record(predictor, objects, protocol, args.seed, r, args.pool, args.top_k)
            done[str(r)] = rec
            held = sum(o == "held" for o in rec.get("outcomes", []))
            print(f"  {name} pile {r}: {held}/{len(rec.get('outcomes', []))} trial grasps held", flush=True)
            if args.out:
                atomic_write_json(args.out, results)
    subset = {k: {i: v for i, v in d.items() if int(i) < args.scenes} for k, d in results["piles"].items()}
    print(report({**results, "piles": {k: subset[k] for k in args.objects}}, args.top_k))


if __name__ == "__main__":
    main()
