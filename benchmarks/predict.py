"""Paper-scale inference latency, before/after: ``GraspPredictor.predict`` on a real 20000-point view.

    OMP_NUM_THREADS=1 python benchmarks/predict.py --threads 1 --before d72a798
    OMP_NUM_THREADS=2 python benchmarks/predict.py --threads 2 --before d72a798

PointNeXt-B (20000 -> 2000 contacts, C = 240, attention), Bayesian loss with its flow, reconstruction
head (built; predict does not run it), random weights (seed 0) copied into both versions. ``before`` is
the package at ``--before`` (imported from ``git archive`` next to the working tree, benchmarks/_baseline.py),
``after`` the working tree; the calls alternate, median of ``--rounds``. Normals are estimated and the
table plane is fitted, as ``predict(points)`` does by default. The grasps of both are compared.
"""

from __future__ import annotations

import argparse
import glob
import inspect
import statistics
from pathlib import Path

import _baseline
import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--before", default="d72a798", help="commit of the baseline")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--rounds", type=int, default=9)
    ap.add_argument(
        "--scene", default=None, help="scene .npz (default: the first of data/cache/cpu_everyday)"
    )
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    base = _baseline.load(args.before)
    from vmfcontact.checkpoint import build_model
    from vmfcontact.predict import GraspPredictor

    cfg = _baseline.compose(["encoder=pointnext", "loss=bayes", "recon=true", "logger=none"])
    torch.manual_seed(0)
    with base.active():
        old_model, _ = base.train.build_model(cfg)
    new_model, _ = build_model(cfg)
    new_model.load_state_dict(old_model.state_dict())
    kw = dict(num_points=int(cfg.data.num_points), min_height=cfg.data.min_height)
    # both with the widths as predicted (a version from before width_offset has no such option)
    older = "width_offset" not in inspect.signature(base.predict.GraspPredictor).parameters
    before = base.predict.GraspPredictor(old_model, **kw, **({} if older else {"width_offset": 0.0}))
    after = GraspPredictor(new_model, **kw, width_offset=0.0)
    scene = (
        args.scene
        or sorted(
            glob.glob(str(ROOT / "data/cache/cpu_everyday/scene_*.npz"))
            or glob.glob("/work/main/data/cache/cpu_everyday/scene_*.npz")
        )[0]
    )
    with np.load(scene) as z:
        points = z["points"].astype(np.float64)
    g_old, g_new = before.predict(points), after.predict(points)  # warm-up, and the outputs compared
    same_index = np.array_equal(g_old.point_index, g_new.point_index)
    diff = {
        f: float(np.nanmax(np.abs(getattr(g_old, f) - getattr(g_new, f))))
        for f in ("contacts", "baselines", "approaches", "widths", "scores", "posterior_kappa")
    }
    t = _baseline.interleaved(
        {"before": lambda: before.predict(points), "after": lambda: after.predict(points)}, args.rounds
    )
    tb, ta = statistics.median(t["before"]), statistics.median(t["after"])
    print(
        f"\npredict: {len(points)} points ({Path(scene).name}) -> {len(g_new)} grasps, PointNeXt-B + "
        "Bayesian + recon, "
        f"{args.threads} thread(s), median of {args.rounds} interleaved rounds"
    )
    print("| version | latency s | speed-up |")
    print("|---|---|---|")
    print(f"| before ({args.before}) | {tb:.3f} | 1.00x |")
    print(f"| after (working tree) | {ta:.3f} | {tb / ta:.2f}x |")
    print(
        f"same contact indices: {same_index}; max |before - after|: "
        + ", ".join(f"{k} {v:.2g}" for k, v in diff.items())
    )


if __name__ == "__main__":
    main()
