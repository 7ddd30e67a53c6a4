"""Benchmark data generation: scenes per minute with 1 and 2 workers and the time split by stage.

    .venv/bin/python benchmarks/generate.py --scenes 12 --workers 1 2 [--objects everyday] [--renderer auto]

Runs the real pipeline (``vmfcontact.generate.run``, default config: 640x480, dex noise, 3-5 objects,
pile) into a temporary folder and prints a markdown table. The target is the paper's 1600 scenes in under
an hour (26.7 scenes/min) on a 2-core machine.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from vmfcontact import CONF_DIR

ROOT = Path(__file__).resolve().parents[1]
TARGET = 1600 / 60  # scenes per minute


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=12)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--objects", default="everyday")
    ap.add_argument("--renderer", default="auto", choices=["auto", "egl", "tiny"])
    ap.add_argument("--layout", default="pile", choices=["pile", "packed"])
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    from vmfcontact.generate import run

    overrides = [
        f"objects={args.objects}",
        f"sim.camera.renderer={args.renderer}",
        f"sim.scene.layout={args.layout}",
    ]
    with initialize_config_dir(CONF_DIR, version_base="1.3"):  # python -m vmfcontact.generate <overrides>
        base = compose("generate", overrides)
    rows = []
    for w in args.workers:
        with tempfile.TemporaryDirectory() as tmp:
            cfg = OmegaConf.to_container(base, resolve=True)
            cfg.update(out_dir=tmp, num_scenes=args.scenes, workers=w, seed=args.seed, progress=False)
            s = run(cfg)
        n = s["generated"]
        stage = {k: v / n for k, v in s["stage_seconds"].items()}
        rows.append((w, s["scenes_per_minute"], stage, s["mean_grasps_per_scene"], s["mean_points"]))

    cam = base.sim.camera
    print(
        f"\n{args.scenes} scenes per run, objects={args.objects}, layout={args.layout}, "
        f"{cam.width}x{cam.height}, "
        f"noise={cam.noise}, renderer={args.renderer}\n"
    )
    print(
        "| workers | scenes/min | 1600 scenes take | vs target (26.7/min) | physics s/scene "
        "| rendering s/scene "
        "| labelling s/scene | writing s/scene | grasps/scene |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for w, spm, st, g, _ in rows:
        print(
            f"| {w} | {spm:.1f} | {1600 / spm / 60:.2f} h | {spm / TARGET:.2f}x | {st['physics']:.2f} | "
            f"{st['rendering']:.2f} | {st['labelling']:.2f} | {st['writing']:.3f} | {g:.0f} |"
        )
    print("\nStage times are per scene inside a worker (CPU seconds of that worker, summed over workers).")


if __name__ == "__main__":
    main()
