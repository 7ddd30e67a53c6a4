"""Evidence estimators side by side: what each conf/flow option costs at inference, and what it buys.

    python benchmarks/evidence.py                          # every conf/flow option; batch 1 and 8; ~15 min on
    2 CPU threads
    python benchmarks/evidence.py --quick                  # batch 1, one repeat, one short training: ~2 min
    (runs; quality not meaningful)
    python benchmarks/evidence.py --batch 1 8 --options residual coupling --ckpt PATH/last.ckpt

Three tables, each timed round-robin (variants interleaved, best of --repeats), so load from other processes
hits every variant alike; read the ratios, not the absolute seconds.

1. Inference at paper scale (PointNeXt-B, N = 20000 -> N' = 2000, C = 240, eval mode, no_grad, a real scene
   from data/cache resampled to N points, else a synthetic cloud): the deterministic forward (encoder +
   heads, no flow, no posterior), the whole model with each option's flow evidence + posterior update, and
   a 5-member deterministic ensemble; ratios against the deterministic forward. "flow + posterior" is also
   timed alone on the same features (a sharper estimate of the overhead than the difference of two forwards).
   Each flow is first fitted for a few steps on that scene's features so no layer is at its identity init.
2. The full-dimensional residual flow alone on one cloud's 2000 x 240 features (the paper's setup: 4 blocks
   LipschitzMLP [240, 512, 512, 240], 20-GMM; conf/flow/residual_truncated.yaml): normflows' own eval
   ``log_prob`` (>= 21 power-series terms with a fresh random probe each call), at its zero init (what
   normflows' default) and after the fit, against the deterministic truncated series (K terms, P probes);
   error against the exact log-det (240 VJPs + slogdet) on a 256-point subsample.
3. Quality on trained demo-scale models (the demo's widths and scenes: ID = everyday objects, OOD = blobs):
   AUSE of the epistemic ranking (-log m; degrees, lower is better), AUSE of the aleatoric one for
   reference, OOD AUROC per contact on object points (-log m as the OOD score) and the mean log-evidence on
   ID / OOD object contacts, computed by the project's own evaluation code (vmfcontact.evaluate).
   The encoder, heads and reconstruction head are trained once per encoder seed (--encoders, 1500 steps
   each, the demo's) with the NLL schedule (loss=bayes with pretrain_steps = max_steps: no flow takes part);
   then each option's flow is fitted by its KL loss on the frozen training-split features (--seeds flow
   seeds) and swapped in.
   Why: the flow's input is detached (flow.detach_input), so a flow never shapes the encoder; a shared
   encoder gives every option the same features, removes encoder-training noise from the comparison and
   keeps the run in minutes. On 5 ID / 6 OOD test scenes the numbers still vary a lot between encoders and
   flow seeds (hence mean ± sd and the per-encoder column): read differences smaller than the sd as none.
   The full-dimensional residual flow is also evaluated with more probes, exact traces and the exact
   log-det (same weights), isolating the estimator from the flow.
"""

from __future__ import annotations

import argparse
import glob
import math
import os
import time
from collections.abc import Callable
from pathlib import Path

import hydra
import numpy as np
import torch
from hydra import compose, initialize_config_dir
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, open_dict
from torch import Tensor
from torch.utils.data import DataLoader

from vmfcontact import CONF_DIR
from vmfcontact.data.datamodule import SceneDataModule, SceneDataset, collate_scenes
from vmfcontact.distributions import vmf
from vmfcontact.nn.flow import DensityFlow, probe_vectors
from vmfcontact.nn.model import GraspOutput, VmfContact

ROOT = Path(__file__).resolve().parents[1]
OPTIONS = sorted(p.stem for p in (Path(CONF_DIR) / "flow").glob("*.yaml"))
# per-option overrides for the smoke-scale quality run (the demo preset sets latent_dim 8 for every flow):
# residual_truncated is about the full features, so keep them
SMOKE_OVERRIDES = {"residual_truncated": ["flow.latent_dim=null"]}


def _compose(overrides: list[str], out_dir: str | None = None) -> DictConfig:
    with initialize_config_dir(CONF_DIR, version_base="1.3"):
        cfg = compose("train", overrides=overrides, return_hydra_config=out_dir is not None)
    if out_dir is not None:  # run() reads its run directory from the Hydra config
        with open_dict(cfg):
            cfg.hydra.runtime.output_dir = out_dir
        HydraConfig.instance().set_config(cfg)
        with open_dict(cfg):
            del cfg["hydra"]
    return cfg


def _timer(
    variants: dict[str, Callable[[], object]], repeats: int, keep: bool = False
) -> tuple[dict[str, float], dict[str, list]]:
    """Best wall time of each variant, the variants interleaved (one warm-up call each first), and, with
    ``keep``, every call's result (warm-up first) by variant."""
    outputs: dict[str, list] = {k: [] for k in variants}
    best = {k: math.inf for k in variants}
    for r in range(repeats + 1):
        for k, fn in variants.items():
            t = time.perf_counter()
            out = fn()
            if r > 0:
                best[k] = min(best[k], time.perf_counter() - t)
            if keep:
                outputs[k].append(out)
    return best, outputs


def _fit(flow: DensityFlow, feats: Tensor, steps: int, lr: float, batch: int = 1024, seed: int = 0) -> float:
    """Fit ``flow`` by its KL loss on features ``(M, C)`` (train mode, minibatches); returns seconds."""
    g = torch.Generator().manual_seed(seed)
    opt = torch.optim.Adam(flow.parameters(), lr=lr)
    flow.train()
    t = time.perf_counter()
    for _ in range(steps):
        idx = torch.randint(0, len(feats), (min(batch, len(feats)),), generator=g)
        loss = flow.loss(feats[idx])
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(flow.parameters(), 1.0)
        opt.step()
        flow.update_lipschitz(5)
    return time.perf_counter() - t


def _scene_batch(n: int, b: int) -> tuple[dict[str, Tensor], str]:
    files = sorted(glob.glob(str(ROOT / "data/cache/*everyday*/scene_*.npz"))) or sorted(
        glob.glob(str(ROOT / "data/cache/*/scene_*.npz"))
    )
    if files:
        torch.manual_seed(0)
        item = SceneDataset(files[:1], num_points=n, num_gt_points=1024)[0]
        return collate_scenes([item] * b), Path(files[0]).name
    g = torch.Generator().manual_seed(0)  # a box-shaped clutter surface with upward normals
    pts = torch.rand(b, n, 3, generator=g) * torch.tensor([0.3, 0.3, 0.1])
    return {"points": pts, "normals": torch.tensor([0.0, 0.0, 1.0]).expand(b, n, 3).contiguous()}, "synthetic"


def _flow_and_posterior(model: VmfContact, out: GraspOutput) -> tuple[Tensor, Tensor]:
    """What ``VmfContact.forward`` adds to the deterministic forward: evidence, then the posterior update."""
    log_m = model.flow.evidence_from_log_prob(model.flow.log_prob(out.features))
    k0 = torch.full_like(log_m, model.prior_concentration)
    return vmf.posterior_update(
        out.prior_direction, k0, out.baseline, log_m.exp(), exact=model.exact_posterior
    )


def _describe(flow: DensityFlow) -> str:
    est = flow.estimator if flow.family == "residual" else "closed form"
    if flow.family == "residual" and flow.estimator == "truncated":
        est += f" K={flow.eval_terms} P={len(flow.probes)}"
    return f"{flow.family}, {est}, H={flow.latent_dim}"


# ------------------------------------------------------------------------------------------------ table 1


def _inference_variants(
    model: VmfContact, flows: dict[str, DensityFlow], xyz: Tensor, normals: Tensor, out: GraspOutput
) -> dict[str, Callable[[], object]]:
    """Table 1's timed calls: deterministic forward, whole model per flow, 5-member ensemble, flow + posterior
    alone."""

    def deterministic():
        return model(xyz, normals, use_flow=False, use_folding=False)

    def whole(flow: DensityFlow):
        def fn():
            model.flow = flow
            return model(xyz, normals, use_folding=False)

        return fn

    def alone(flow: DensityFlow):
        def fn():
            model.flow = flow
            return _flow_and_posterior(model, out)

        return fn

    return {
        "deterministic": deterministic,
        **{opt: whole(f) for opt, f in flows.items()},
        "5-member ensemble": lambda: [deterministic() for _ in range(5)],
        **{f"alone:{opt}": alone(f) for opt, f in flows.items()},
    }


def table_inference(args) -> dict[str, DensityFlow]:
    cfg = _compose(["encoder=pointnext", "loss=bayes", "recon=false", "logger=none"])
    torch.manual_seed(0)
    model = VmfContact(
        hydra.utils.instantiate(cfg.encoder),
        hydra.utils.instantiate(cfg.model.heads, _convert_="all"),
        prior_concentration=cfg.model.prior_concentration,
    ).eval()
    flows: dict[str, DensityFlow] = {}
    batch, source = _scene_batch(args.points, max(args.batch))
    with torch.no_grad():
        scene_feats = model.encoder(batch["points"][:1]).features[0]  # (2000, 240)
    for opt in args.options:
        torch.manual_seed(0)
        np.random.seed(0)
        flows[opt] = hydra.utils.instantiate(_compose([f"flow={opt}"]).flow, _convert_="all")
        secs = _fit(flows[opt], scene_feats, args.paper_fit_steps, lr=1e-2)
        print(
            f"[1] {opt}: fitted {args.paper_fit_steps} steps on the scene's features in {secs:.1f}s",
            flush=True,
        )
    for b in args.batch:
        xyz, normals = batch["points"][:b], batch["normals"][:b]
        with torch.no_grad():
            out = model(xyz, normals, use_flow=False, use_folding=False)

        variants = _inference_variants(model, flows, xyz, normals, out)
        for f in flows.values():
            f.eval()
        with torch.no_grad():
            best, _ = _timer(variants, args.repeats)
        model.flow = None
        det = best["deterministic"]
        print(
            f"\n### 1. Inference, PointNeXt-B, N={args.points} -> N'=2000, C=240, batch {b}, CPU, "
            f"{args.threads} threads, "
            f"best of {args.repeats} ({source})"
        )
        print(
            "| variant | evidence | infer s | ratio vs deterministic | flow + posterior alone ms | "
            "(deterministic + alone) / deterministic |"
        )
        print("|---|---|---|---|---|---|")
        print(f"| deterministic (encoder + heads) | none | {det:.3f} | 1.00x | - | - |")
        for opt in args.options:
            a = best[f"alone:{opt}"]
            print(
                f"| vMF-Contact, flow={opt} | {_describe(flows[opt])} | {best[opt]:.3f} | "
                f"{best[opt] / det:.2f}x | "
                f"{1000 * a:.1f} | {(det + a) / det:.3f}x |"
            )
        ens = best["5-member ensemble"]
        print(
            f"| 5-member deterministic ensemble | member spread | {ens:.3f} | {ens / det:.2f}x | - | - |",
            flush=True,
        )
    return flows


# ------------------------------------------------------------------------------------------------ table 2


def table_full_dim_residual(args, fitted: DensityFlow | None) -> None:
    def fresh() -> DensityFlow:
        torch.manual_seed(0)
        np.random.seed(0)
        return hydra.utils.instantiate(_compose(["flow=residual_truncated"]).flow, _convert_="all")

    cfg = _compose(["encoder=pointnext", "loss=bayes", "logger=none"])
    torch.manual_seed(0)
    encoder = hydra.utils.instantiate(cfg.encoder).eval()
    batch, source = _scene_batch(args.points, 1)
    with torch.no_grad():
        feats = encoder(batch["points"]).features[0]  # (2000, 240)
    init = fresh()
    init.train()
    with torch.no_grad():
        init.log_prob(feats)  # batch-norm statistics of this cloud
    if fitted is None:
        fitted = fresh()
        _fit(fitted, feats, args.paper_fit_steps, lr=1e-2)
    flows = {"zero init": init.eval(), "fitted": fitted.eval()}
    with torch.no_grad():
        u = {k: f.latent(feats) for k, f in flows.items()}
        sub = u["fitted"][:256]
        exact_sub = fitted.latent_log_prob(sub, "exact")
    settings = [(1, 1), (2, 1), (4, 1), (4, 4), (8, 1)]

    def truncated(k: int, p: int) -> Callable[[], Tensor]:
        probes = probe_vectors(fitted.latent_dim, p, 0)

        def fn():
            fitted.probes, fitted.eval_terms = probes, k
            return fitted.latent_log_prob(u["fitted"], "truncated")

        return fn

    variants = {f"normflows eval, {k}": (lambda k=k: flows[k].flow.log_prob(u[k])) for k in flows}
    variants.update({f"truncated K={k} P={p}": truncated(k, p) for k, p in settings})
    with torch.no_grad():
        best, outs = _timer(variants, args.repeats_flow, keep=True)
        same = {k: torch.equal(v[0], v[1]) for k, v in outs.items()}
        errors = {}
        for k, p in settings:
            truncated(k, p)()  # sets K and P
            errors[(k, p)] = float((fitted.latent_log_prob(sub, "truncated") - exact_sub).abs().mean())
        nf_err = float((fitted.flow.log_prob(sub) - exact_sub).abs().mean())
    ref0, ref1 = best["normflows eval, zero init"], best["normflows eval, fitted"]
    print(
        f"\n### 2. Full-dimensional residual flow alone: 2000 x 240 features ({source}, untrained "
        "PointNeXt-B), 4 blocks "
        f"LipschitzMLP [240, 512, 512, 240], 20-GMM; best of {args.repeats_flow}"
    )
    print(
        "| log-det in eval mode | s | speed-up vs normflows (zero init / fitted) | mean abs error vs exact, "
        "nats (256 pts) | two calls equal |"
    )
    print("|---|---|---|---|---|")
    print(
        f"| normflows eval (>= 21 terms, random probe), zero init (the paper's setup) | {ref0:.2f} | 1x / - "
        "| - | - |"
    )
    print(
        f"| normflows eval, fitted {args.paper_fit_steps} steps | {ref1:.2f} | - / 1x | {nf_err:.3g} | "
        f"{same['normflows eval, fitted']} |"
    )
    for k, p in settings:
        t = best[f"truncated K={k} P={p}"]
        print(
            f"| truncated series K={k}, P={p}, fitted flow | {t:.3f} | {ref0 / t:.0f}x / {ref1 / t:.0f}x | "
            f"{errors[(k, p)]:.3g} | {same[f'truncated K={k} P={p}']} |"
        )
    fitted.probes, fitted.eval_terms = probe_vectors(fitted.latent_dim, 1, 0), 4
    print(flush=True)


# ------------------------------------------------------------------------------------------------ table 3


def _train_smoke_model(args, seed: int) -> Path:
    out_dir = (
        ROOT / "outputs" / "benchmarks" / "evidence" / f"{time.strftime('%Y-%m-%d_%H-%M-%S')}_seed{seed}"
    )
    from vmfcontact.train import run

    cfg = _compose(
        [
            "experiment=demo",
            "encoder=pointnext",
            "loss=bayes",
            f"recon={str(args.recon).lower()}",
            f"seed={seed}",
            f"max_steps={args.train_steps}",
            f"pretrain_steps={args.train_steps}",
            "logger=none",
            "run_test=false",
            "trainer.check_val_every_n_epoch=100000",
            "+trainer.num_sanity_val_steps=0",
        ],
        str(out_dir),
    )
    t = time.perf_counter()
    run(cfg)
    secs = time.perf_counter() - t
    print(f"[3] encoder {seed}: trained {args.train_steps} NLL steps in {secs:.0f}s -> {out_dir}", flush=True)
    return out_dir / "checkpoints" / "last.ckpt"


def _features(model: VmfContact, files: list[Path], data: dict, passes: int) -> Tensor:
    """Contact features ``(M, C)`` of the training scenes, ``passes`` augmented draws each (as in
    training)."""
    ds = SceneDataset(files, data["num_points"], 1024, rotate=True, jitter=data.get("jitter", 0.001))
    torch.manual_seed(0)
    out = []
    with torch.no_grad():
        for _ in range(passes):
            for batch in DataLoader(ds, batch_size=4, collate_fn=collate_scenes):
                out.append(model.encoder(batch["points"]).features.flatten(0, 1))
    return torch.cat(out)


# the same fitted weights of the truncated residual flow, evaluated with other estimators
SAME_WEIGHTS = (
    ("P=4 probes", {"probes": 4}),
    ("exact traces", {"probes": None}),
    ("exact log-det", {"estimator": "exact"}),
)


def _quality_of_encoder(args, ckpt: Path, encoder: int, rows: dict[tuple[str, str], list[dict]]) -> int:
    """Fit every option's flow (``args.seeds`` seeds) on one checkpoint's frozen features; append to
    ``rows``."""
    from vmfcontact.checkpoint import load_checkpoint
    from vmfcontact.evaluate import evaluate_split, ood_detection

    model, objective, cfg, step = load_checkpoint(ckpt)
    data = dict(cfg["data"])
    dm = SceneDataModule.of_run(data, ood_dir=data["ood_dir"])
    dm.setup("test")
    feats = _features(model, dm.splits["train"], data, args.feature_passes)
    n_train = len(dm.splits["train"])
    print(
        f"[3] encoder {encoder}: {len(feats)} training-split contact features ({n_train} scenes x "
        f"{args.feature_passes})"
    )

    def loader(split: str) -> DataLoader:
        ds = SceneDataset(
            dm.splits[split], data["num_points"], data["num_gt_points"], rotate=False, jitter=0.0
        )
        return DataLoader(ds, batch_size=4, collate_fn=collate_scenes)

    def evaluate(flow: DensityFlow) -> dict:
        model.flow = flow.eval()
        res = {}
        for split in ("test", "ood"):
            torch.manual_seed(0)  # the same point subsets for every option
            res[split] = evaluate_split(model, objective, loader(split))
        (m_id, _, sc_id), (_, _, sc_ood) = res["test"], res["ood"]
        # contacts on object points; the epistemic score is -log m
        ev_id, ev_ood = (-sc.grouped("epistemic")["per_contact"] for sc in (sc_id, sc_ood))
        return {
            "encoder": encoder,
            "ause_ep": m_id["ause_ep"],
            "ause_al": m_id["ause_al"],
            "auroc": ood_detection(-ev_id, -ev_ood)["auroc"],
            "ev_id": float(ev_id.mean()),
            "ev_ood": float(ev_ood.mean()),
            "n": (len(ev_id), len(ev_ood)),
            "log_m": torch.cat([ev_id, ev_ood]),
        }

    for opt in args.options:
        overrides = [
            "experiment=demo",
            "encoder=pointnext",
            "loss=bayes",
            f"flow={opt}",
            *SMOKE_OVERRIDES.get(opt, []),
        ]
        fcfg = _compose(overrides).flow
        for seed in range(args.seeds):
            torch.manual_seed(seed)
            np.random.seed(seed)  # normflows' residual blocks draw power-series lengths from numpy
            flow = hydra.utils.instantiate(fcfg, _convert_="all")
            secs = _fit(flow, feats, args.flow_steps, lr=args.flow_lr, seed=seed)
            r = {**evaluate(flow), "fit_s": secs}
            rows.setdefault((opt, _describe(flow)), []).append(r)
            print(
                f"[3] encoder {encoder}, {opt}, seed {seed}: fitted in {secs:.1f}s; AUROC {r['auroc']:.3f}",
                flush=True,
            )
            if flow.family == "residual" and flow.estimator == "truncated":
                for label, change in SAME_WEIGHTS:
                    if "probes" in change:
                        flow.probes = probe_vectors(flow.latent_dim, change["probes"], 0)
                    flow.estimator = change.get("estimator", "truncated")
                    rr = evaluate(flow)
                    rr["delta"] = float((rr["log_m"] - r["log_m"]).abs().mean())
                    rows.setdefault((f"{opt}, same weights", f"{_describe(flow)} ({label})"), []).append(rr)
                    flow.probes, flow.estimator = probe_vectors(flow.latent_dim, 1, 0), "truncated"
    return step


def table_quality(args) -> None:
    ckpts = (
        [Path(c) for c in args.ckpt]
        if args.ckpt
        else [_train_smoke_model(args, s) for s in range(args.encoders)]
    )
    rows: dict[tuple[str, str], list[dict]] = {}  # (option, evidence) -> one result per (encoder, flow seed)
    steps = [_quality_of_encoder(args, ckpt, e, rows) for e, ckpt in enumerate(ckpts)]

    def stat(rs: list[dict], key: str, fmt: str) -> str:
        v = np.array([r[key] for r in rs], dtype=float)
        return f"{v.mean():{fmt}} ± {v.std():{fmt}}" if len(v) > 1 else f"{v[0]:{fmt}}"

    def per_encoder(rs: list[dict]) -> str:
        return " / ".join(
            f"{np.mean([r['auroc'] for r in rs if r['encoder'] == e]):.2f}" for e in range(len(ckpts))
        )

    n_id, n_ood = next(iter(rows.values()))[0]["n"]
    print(
        f"\n### 3. Quality, demo-scale PointNeXt ({len(ckpts)} encoder(s), {'/'.join(map(str, steps))} NLL "
        "steps; "
        f"{n_id} ID / {n_ood} OOD object contacts; flows fitted {args.flow_steps} steps, lr {args.flow_lr}, "
        "on frozen "
        f"features; mean ± sd over encoders x {args.seeds} flow seeds)"
    )
    print(
        "| option | evidence | AUSE ep (deg) | AUSE al (deg) | OOD AUROC (contacts) | AUROC per encoder | "
        "mean log m ID | "
        "mean log m OOD | fit s | mean abs diff of log m vs K=4 P=1 (nats) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for (opt, desc), rs in rows.items():
        fit = stat(rs, "fit_s", ".1f") if "fit_s" in rs[0] else "-"
        delta = stat(rs, "delta", ".2f") if "delta" in rs[0] else "-"
        print(
            f"| {opt} | {desc} | {stat(rs, 'ause_ep', '.2f')} | {stat(rs, 'ause_al', '.2f')} | "
            f"{stat(rs, 'auroc', '.3f')} | "
            f"{per_encoder(rs)} | {stat(rs, 'ev_id', '.2f')} | {stat(rs, 'ev_ood', '.2f')} | {fit} | {delta} "
            "|"
        )
    print(flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--options", nargs="+", default=OPTIONS, choices=OPTIONS, help="conf/flow options")
    ap.add_argument("--batch", nargs="+", type=int, default=[1, 8])
    ap.add_argument("--points", type=int, default=20000)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3, help="table 1: best of this many (interleaved)")
    ap.add_argument(
        "--repeats-flow", type=int, default=1, help="table 2: best of this many (after one warm-up call)"
    )
    ap.add_argument(
        "--paper-fit-steps", type=int, default=5, help="tables 1-2: fit steps of each flow before timing"
    )
    ap.add_argument(
        "--ckpt", nargs="+", default=None, help="table 3: trained checkpoints to use (skips the training)"
    )
    ap.add_argument("--encoders", type=int, default=2, help="table 3: encoders to train (seeds 0, 1, ...)")
    ap.add_argument(
        "--train-steps", type=int, default=1500, help="table 3: NLL steps of each encoder (the demo's)"
    )
    ap.add_argument(
        "--recon",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="table 3: train with the reconstruction head (the demo's and the paper's model)",
    )
    ap.add_argument(
        "--feature-passes", type=int, default=3, help="table 3: augmented draws of each training scene"
    )
    ap.add_argument("--flow-steps", type=int, default=400, help="table 3: fit steps of each flow")
    ap.add_argument("--flow-lr", type=float, default=3e-3)
    ap.add_argument(
        "--seeds", type=int, default=5, help="table 3: flow seeds per option (the encoder is shared)"
    )
    ap.add_argument("--tables", nargs="+", type=int, default=[1, 2, 3], choices=[1, 2, 3])
    ap.add_argument(
        "--quick",
        action="store_true",
        help="batch 1, one repeat; one encoder, 100 steps; 150 flow steps, 1 seed",
    )
    args = ap.parse_args()
    if args.quick:
        args.batch, args.repeats = [1], 1
        args.train_steps, args.flow_steps, args.feature_passes, args.seeds, args.encoders = 100, 150, 1, 1, 1
    torch.set_num_threads(args.threads)
    os.chdir(ROOT)  # the configs' data paths are relative to the repository root
    t = time.perf_counter()
    flows = table_inference(args) if 1 in args.tables else {}
    if 2 in args.tables:
        table_full_dim_residual(args, flows.get("residual_truncated"))
    if 3 in args.tables:
        table_quality(args)
    print(f"total {time.perf_counter() - t:.0f}s")


if __name__ == "__main__":
    main()
