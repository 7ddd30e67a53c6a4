"""Small-scale training speed, before/after: optimiser steps per minute of a model (by default the
``experiment=table2`` one with reconstruction: PointNeXt tiny-S, 2048 -> 256 points, flow + FoldingNet;
``--config`` another), on real scenes.

    OMP_NUM_THREADS=1 python benchmarks/train_speed.py --threads 1 --before d72a798
    OMP_NUM_THREADS=2 python benchmarks/train_speed.py --threads 2 --before d72a798
    # the paper configuration (residual flow on the 48-d features), e.g. before the evidence at the matched
    # contacts only; its steps after pre-training take seconds, so fewer of them
    OMP_NUM_THREADS=1 python benchmarks/train_speed.py --before 584f6c0 --config experiment=cpu_paper \
        --steps 8 --rounds 3

One step as Lightning runs it here: next batch from a DataLoader (num_workers 0, the config's batch size;
``after`` with ``data.cache_scenes``, warmed by one epoch over the ``--files`` scenes: the steady state of a
run's later epochs), forward + objective, backward, the finite-gradient check, gradient
clipping at 1.0, the module's optimiser step (AdamW as ``configure_optimizers`` builds it), the flow's
Lipschitz update. Two phases: ``during`` pre-training (flow and reconstruction off) and ``after`` it (both
on).
``before`` is the package at ``--before`` (benchmarks/_baseline.py), ``after`` the working tree, with the same
initial weights; ``--steps`` steps per variant per round, rounds interleaved, median. The losses of both on
the same first batch are printed (they should agree within float rounding). Validation is not timed.
"""

from __future__ import annotations

import argparse
import glob
import statistics
from pathlib import Path

import _baseline
import torch

ROOT = Path(__file__).resolve().parents[1]


def _stepper(pkg, module, files, cfg, cache: bool, seed: int):
    """A function running ``steps`` training steps of ``module`` with its own data loader."""
    dm = pkg.data_datamodule
    extra = {"cache": True} if cache else {}
    ds = dm.SceneDataset(
        files,
        cfg.data.num_points,
        cfg.data.num_gt_points,
        rotate=True,
        jitter=cfg.data.jitter,
        min_height=cfg.data.min_height,
        **extra,
    )
    g = torch.Generator().manual_seed(seed)
    loader = torch.utils.data.DataLoader(
        ds, batch_size=cfg.data.batch_size, shuffle=True, collate_fn=dm.collate_scenes, generator=g
    )
    it = iter(loader)
    opt = module.configure_optimizers()
    opt = opt["optimizer"] if isinstance(opt, dict) else opt
    params = [p for p in module.parameters() if p.requires_grad]
    step = getattr(module, "step_loss", None) or module._step  # the --before package may predate step_loss

    def run(steps: int) -> None:
        nonlocal it
        module.train()
        for _ in range(steps):
            try:
                batch = next(it)
            except StopIteration:
                it = iter(loader)
                batch = next(it)
            loss = step(batch)[0]
            opt.zero_grad(set_to_none=True)
            loss.backward()
            module.on_before_optimizer_step(opt)
            torch.nn.utils.clip_grad_norm_(params, 1.0)
            opt.step()
            module.on_train_batch_end(None, batch, 0)

    return run


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--before", default="d72a798")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--data", default=None, help="scene directory (default: data/cache/cpu_everyday)")
    ap.add_argument(
        "--files", type=int, default=64, help="scenes used (the cache is warmed on all of them first)"
    )
    ap.add_argument("--batch", type=int, default=None, help="batch size (default: the config's)")
    ap.add_argument(
        "--config",
        nargs="+",
        default=["experiment=table2", "recon=true"],
        help="train.py overrides of the model timed (default: experiment=table2 recon=true)",
    )
    ap.add_argument(
        "--profile", action="store_true", help="cProfile the working tree's steps after pre-training"
    )
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    data = args.data or next(
        d
        for d in (ROOT / "data/cache/cpu_everyday", Path("/work/main/data/cache/cpu_everyday"))
        if d.is_dir()
    )
    files = sorted(glob.glob(str(Path(data) / "scene_*.npz")))[: args.files]
    base = _baseline.load(args.before)
    import vmfcontact.data.datamodule as new_dm
    from vmfcontact.checkpoint import build_model
    from vmfcontact.lit import VmfContactModule

    over = [] if args.batch is None else [f"data.batch_size={args.batch}"]
    cfg = _baseline.compose([*args.config, "logger=none", f"data.data_dir={data}", *over])
    new_pkg = type("pkg", (), {"data_datamodule": new_dm})
    rows = []
    for phase, pretrain in (("during pre-training", 10**9), ("after pre-training", 0)):
        torch.manual_seed(0)
        with base.active():
            m_old, o_old = base.train.build_model(cfg)
            mod_old = base.lit.VmfContactModule(
                m_old, o_old, lr=cfg.optim.lr, flow_lr=cfg.optim.flow_lr, scheduler="none"
            )
        m_new, o_new = build_model(cfg)
        m_new.load_state_dict(m_old.state_dict())
        mod_new = VmfContactModule(m_new, o_new, lr=cfg.optim.lr, flow_lr=cfg.optim.flow_lr, scheduler="none")
        o_old.pretrain_steps = o_new.pretrain_steps = pretrain
        # same first batch, same weights: the losses
        ds = new_dm.SceneDataset(
            files[: cfg.data.batch_size],
            cfg.data.num_points,
            cfg.data.num_gt_points,
            min_height=cfg.data.min_height,
        )
        batch = new_dm.collate_scenes([ds[i] for i in range(len(ds))])
        mod_old.train(), mod_new.train()
        torch.manual_seed(1)  # the same draws (dropout, the density fit's subset) for both
        l_old, p_old = (getattr(mod_old, "step_loss", None) or mod_old._step)(batch)[:2]
        torch.manual_seed(1)
        l_new, p_new = mod_new.step_loss(batch)[:2]
        po, pn = (
            {k: float(v.detach()) for k, v in p_old.items()},
            {k: float(v.detach()) for k, v in p_new.items()},
        )
        worst = max(abs(po[k] - pn[k]) / max(1e-12, abs(po[k])) for k in po)
        print(
            f"[{phase}] loss before {float(l_old):.6f}, after {float(l_new):.6f}; parts {sorted(p_old)}; "
            f"largest relative difference of a part {worst:.1e}",
            flush=True,
        )
        runs = {
            "before": _stepper(base, mod_old, files, cfg, False, 1),
            "after": _stepper(new_pkg, mod_new, files, cfg, True, 1),
        }
        for r in runs.values():
            r(-(-len(files) // cfg.data.batch_size))  # warm-up: one epoch (fills the scene cache)
        if args.profile and pretrain == 0:
            import cProfile
            import pstats

            cProfile.runctx("runs['after'](args.steps)", globals(), locals(), "/tmp/train_speed.prof")
            pstats.Stats("/tmp/train_speed.prof").sort_stats("tottime").print_stats(30)
        t = _baseline.interleaved({k: (lambda r=r: r(args.steps)) for k, r in runs.items()}, args.rounds)
        spm = {k: 60 * args.steps / statistics.median(v) for k, v in t.items()}
        rows.append((phase, spm["before"], spm["after"]))
    print(
        f"\n{' '.join(args.config)} (batch {cfg.data.batch_size}, {cfg.data.num_points} -> "
        f"{cfg.encoder.num_contacts} points), "
        f"{args.threads} thread(s), {args.steps} steps x {args.rounds} interleaved rounds, median"
    )
    print(f"| phase | before ({args.before}) steps/min | after steps/min | speed-up |")
    print("|---|---|---|---|")
    for phase, b, a in rows:
        print(f"| {phase} | {b:.0f} | {a:.0f} | {a / b:.2f}x |")


if __name__ == "__main__":
    main()
