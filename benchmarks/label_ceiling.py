"""The ceiling of a perfect learner: execute the matched training targets at the contact candidates.

    python benchmarks/label_ceiling.py                       # 12 everyday pile scenes, 30 trials per option
    and scene
    python benchmarks/label_ceiling.py --scenes 6 --trials 20 --objects blobs
    python benchmarks/label_ceiling.py --gripper robotiq_2f85 --options 0.01:none
    python benchmarks/label_ceiling.py --objects pile_test --sim 'scene.scale_range=[0.8,1.0]'  # VGN's scales

A model trained on targets made by ``vmfcontact.data.targets.match_grasps`` can at best output, at each
contact candidate, the ground-truth grasp it was matched to. This script generates scenes with the default
simulation settings (``conf/sim/default.yaml``: 640x480 noisy view, depth-scale correction, dense labels),
picks the candidates the way the model does (points above the table, ``--num-points`` of them, farthest
point sampling down to ``--contacts``), matches them with each option, and executes the matched target at
the candidate point in the simulator (``vmfcontact.sim.clearing.attempt_grasp``: the hand comes in along
the approach, closes, lifts; the scene is rebuilt for every trial). Success = the object is lifted and held.
Rows: matching radius x normal consistency (the largest angle between the matched baseline and the
candidate's inward normal; "off" is the paper), plus the ground-truth grasps at their own contacts.
"positives" is the fraction of candidates matched (the score head's positive rate).

``--check`` executes only the targets whose swept hand is free of the observed cloud, as the clear CLI's
model policy filters its grasps (``GraspPredictor``'s collision check: the hand opened to width + 2 cm,
boxes grown by 4 mm, swept 5 cm back along the approach): the ceiling of a perfect learner behind the same
filter. The clearing protocol opens the hand fully, so without it ground-truth labels (checked at width +
2 cm) can collide on the way in.
"""

from __future__ import annotations

import argparse
import inspect
import time
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf

from vmfcontact import CONF_DIR
from vmfcontact.data.targets import match_grasps
from vmfcontact.geometry.collision import swept_hand_collisions
from vmfcontact.grasp import Grasps, contact_grasp_to_pose
from vmfcontact.gripper import load_gripper
from vmfcontact.metrics import wilson_interval
from vmfcontact.ops import farthest_point_sample
from vmfcontact.predict import GraspPredictor
from vmfcontact.sim.clearing import ClearingConfig, attempt_grasp
from vmfcontact.sim.objects import load_object_set
from vmfcontact.sim.pipeline import GenConfig, generate_scene, restore_scene

ROOT = Path(__file__).resolve().parents[1]
OPTIONS = [(0.02, None), (0.02, 45.0), (0.01, None), (0.01, 45.0), (0.01, 30.0), (0.005, None), (0.005, 45.0)]


def candidates(
    scene, num_points: int, contacts: int, min_height: float, rng: np.random.Generator
) -> np.ndarray:
    """Indices of the contact candidates in the scene's cloud, chosen as the model's input pipeline does."""
    above = np.flatnonzero(scene.points[:, 2] > min_height)
    pick = rng.choice(above, num_points, replace=len(above) < num_points)
    xyz = torch.as_tensor(scene.points[pick], dtype=torch.float32)[None]
    return pick[farthest_point_sample(xyz, contacts)[0].numpy()]


def free_of_cloud(points: np.ndarray, c, b, a, w, gripper) -> np.ndarray:
    """``(G,)`` bool: whether each target's hand (contacts ``c``, baselines ``b``, approaches ``a``, each
    ``(G, 3)``; widths ``w`` ``(G,)`` m) passes the predictor's swept-hand check against ``points``."""
    clear = OmegaConf.load(Path(CONF_DIR, "clear.yaml"))  # the clear CLI's check: its margin and opening
    as_t = lambda x: torch.as_tensor(np.asarray(x), dtype=torch.float64)  # noqa: E731
    poses = contact_grasp_to_pose(as_t(c), as_t(b), as_t(a), as_t(w), gripper.depth).numpy()
    opening = gripper.pregrasp_opening(w, clear.collision_pregrasp_clearance)
    sweep = inspect.signature(GraspPredictor).parameters["clearance"].default  # the predictor's way in
    return ~swept_hand_collisions(
        points, poses, opening, clearance=sweep, margin=float(clear.collision_margin), hand=gripper
    )


def trial(data, objects, cfg: ClearingConfig, c, b, a, w) -> str:
    """The outcome ("held", "dropped", "collision") of one grasp executed in a fresh copy of the scene by
    ``cfg.gripper``."""
    sim = restore_scene(data, objects)
    try:
        g = Grasps.from_arrays(c[None], b[None], a[None], np.array([w]), depth=cfg.gripper.depth)
        outcome = attempt_grasp(sim, g, cfg).outcome
    finally:
        sim.close()
    return outcome


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--objects", default="everyday")
    ap.add_argument("--scenes", type=int, default=12)
    ap.add_argument("--trials", type=int, default=30, help="matched candidates executed per option and scene")
    ap.add_argument("--num-points", type=int, default=2048)
    ap.add_argument("--contacts", type=int, default=256)
    ap.add_argument(
        "--min-height", type=float, default=0.01, help="m: candidates above the table (data.min_height)"
    )
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--gripper", default="franka", help="conf/gripper option: labels and execution")
    ap.add_argument("--noise", default="dex", choices=["dex", "none"], help="depth noise of the views")
    ap.add_argument("--check", action="store_true", help="execute only targets the swept-hand check passes")
    ap.add_argument(
        "--options", default="all", help="'all' or e.g. '0.005:none,0.01:45' (radius m : angle deg)"
    )
    ap.add_argument(
        "--sim", action="append", default=[], help="a sim override, e.g. 'scene.scale_range=[0.8,1.0]'"
    )
    args = ap.parse_args()
    torch.set_num_threads(1)

    objects = load_object_set(
        OmegaConf.to_container(OmegaConf.load(Path(CONF_DIR, f"objects/{args.objects}.yaml")), resolve=True)
    )
    base = OmegaConf.load(Path(CONF_DIR, "sim/default.yaml"))
    sim = GenConfig.from_dict(OmegaConf.to_container(OmegaConf.merge(base, OmegaConf.from_dotlist(args.sim))))
    sim.scene.min_objects = sim.scene.max_objects = 5
    sim.camera.noise = args.noise
    options = (
        OPTIONS
        if args.options == "all"
        else [
            (float(r), None if a == "none" else float(a))
            for r, a in (o.split(":") for o in args.options.split(","))
        ]
    )
    gripper = load_gripper(args.gripper)
    cfg = ClearingConfig(objects_per_round=5, sim=sim, gripper=gripper)
    rng = np.random.default_rng(args.seed)
    rows = {opt: {"held": 0, "dropped": 0, "collision": 0, "positives": 0.0} for opt in options}
    truth = {"held": 0, "dropped": 0, "collision": 0}
    t0 = time.perf_counter()
    for i in range(args.scenes):
        data = generate_scene(objects, sim, seed=args.seed, index=i, gripper=gripper)[0]
        if len(data.grasp_widths) == 0:
            continue
        idx = candidates(data, args.num_points, args.contacts, args.min_height, rng)
        c = torch.as_tensor(data.points[idx], dtype=torch.float64)[None]
        inward = -torch.as_tensor(data.normals[idx], dtype=torch.float64)[None]
        gt = [
            torch.as_tensor(x, dtype=torch.float64)[None]
            for x in (data.grasp_contacts, data.grasp_baselines, data.grasp_approaches, data.grasp_widths)
        ]
        mask = torch.ones(1, len(data.grasp_widths), dtype=torch.bool)
        for opt in options:
            t = match_grasps(c, *gt, mask, radius=opt[0], inward=inward, max_angle_deg=opt[1])
            m = np.flatnonzero(t.matched[0].numpy())
            rows[opt]["positives"] += len(m) / args.contacts
            if args.check and len(m):
                tb, ta, tw = (x[0, m].numpy() for x in (t.baseline, t.approach, t.width))
                m = m[free_of_cloud(data.points, c[0, m].numpy(), tb, ta, tw, gripper)]
            for j in rng.permutation(m)[: args.trials]:
                rows[opt][
                    trial(
                        data,
                        objects,
                        cfg,
                        c[0, j].numpy(),
                        t.baseline[0, j].numpy(),
                        t.approach[0, j].numpy(),
                        float(t.width[0, j]),
                    )
                ] += 1
        every = np.arange(len(data.grasp_widths))
        if args.check:
            every = every[
                free_of_cloud(
                    data.points, data.grasp_contacts, data.grasp_baselines, data.grasp_approaches,
                    data.grasp_widths, gripper,
                )
            ]  # fmt: skip
        for j in rng.permutation(every)[: args.trials]:
            truth[
                trial(
                    data,
                    objects,
                    cfg,
                    data.grasp_contacts[j],
                    data.grasp_baselines[j],
                    data.grasp_approaches[j],
                    float(data.grasp_widths[j]),
                )
            ] += 1
        print(f"  scene {i}: {len(data.grasp_widths)} labels, {time.perf_counter() - t0:.0f} s", flush=True)

    print(
        f"\nPerfect-learner success on {args.objects} piles{''.join(f', sim.{o}' for o in args.sim)}, "
        f"gripper {gripper.name} ({args.scenes} scenes "
        f"x 5 objects, {args.noise} "
        "depth noise, "
        f"{args.contacts} candidates from {args.num_points} points above {100 * args.min_height:.0f} cm; 95% "
        "Wilson intervals" + ("; targets the swept-hand check passes" if args.check else "") + ")\n"
    )
    print("| matching | positives % | trials | success % | dropped / collision |")
    print("|---|---|---|---|---|")

    def cells(r: dict) -> str:
        n = r["held"] + r["dropped"] + r["collision"]
        lo, hi = wilson_interval(r["held"], n)
        rate = f"{100 * r['held'] / max(n, 1):.1f} ({100 * lo:.0f}-{100 * hi:.0f})"
        return f"{n} | {rate} | {r['dropped']} / {r['collision']}"

    for (radius, ang), r in rows.items():
        name = f"{1000 * radius:.0f} mm, normal {'off' if ang is None else f'<= {ang:.0f} deg'}"
        print(f"| {name} | {100 * r['positives'] / args.scenes:.1f} | {cells(r)} |")
    print(f"| ground truth at its own contact | / | {cells(truth)} |")
    print(f"\n{time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
