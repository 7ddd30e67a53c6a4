"""Why clearing attempts fail: each attempt's grasp width against the object's true extent along its baseline,
and whether the object had any ground-truth grasp at all.

    python benchmarks/failures.py --ckpt results/cpu_runs/cpu/checkpoints/last.ckpt --objects pile_test
    python benchmarks/failures.py --ckpt CKPT --objects everyday --rounds 10 --out failures_everyday.md
    python benchmarks/failures.py --ckpt CKPT --objects egad --extra collision_pregrasp_clearance=null

Replays ``python -m vmfcontact.clear ckpt=CKPT objects=... layout=... rounds=... seed=...`` (the same rounds
and attempts: the measurements below draw no random number from the policy's streams) and, at every
proposal, measures in the simulator:

- ``extent``: how far the object reaches along the grasp's baseline from its contact (m; a ray cast from
  15 cm out back towards the contact: the far side a closing finger must pass). The single view hides that
  side, so the swept-hand check cannot see it; a width well under the extent puts a finger inside the object.
- ``labelled``: whether the label sampler (the oracle's options, ``vmfcontact.clear.oracle_labels``) finds
  any collision-free grasp on that object in the scene as it is: none means no grasp the labels know is
  executable there, so a learner trained on them has no positive to imitate.

Prints one row per outcome x labelled: attempts, median width and extent, and how many widths are more than
1 cm short of the extent; writes the table (``--out``, markdown) and every attempt (the same name, .json).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


class Measured:
    """A clear policy whose every proposal is measured in the live scene (see the module docstring);
    ``oracle``: the :class:`vmfcontact.clear.OraclePolicy` whose ground truth says what is labelled."""

    def __init__(self, policy, oracle) -> None:
        self.policy, self.oracle = policy, oracle
        self.name = policy.name
        self.rows: list[dict] = []
        self.rng = np.random.default_rng(0)  # the label sampler's own stream

    def propose(self, obs, rng):
        import pybullet as p

        from vmfcontact.sim.clearing import object_under

        grasp = self.policy.propose(obs, rng)
        if grasp is None:
            return None
        c, b = grasp.contacts[0], grasp.baselines[0]
        near = object_under(obs.points, obs.object_ids, c)
        body = obs.scene.bodies[near] if near >= 0 else None
        cid = obs.scene.client
        hit = p.rayTest((c + 0.15 * b).tolist(), (c + 0.002 * b).tolist(), physicsClientId=cid)[0]
        extent = float(np.dot(np.asarray(hit[3]) - c, b)) if body is not None and hit[0] == body else None
        labelled = None
        if body is not None:
            labelled = bool((self.oracle.ground_truth(obs, self.rng).object_ids == near).any())
        self.rows.append({"width": float(grasp.widths[0]), "extent": extent, "labelled": labelled})
        return grasp


def table(rows: list[dict]) -> str:
    """Markdown: one row per (outcome, labelled) with counts and medians (cm)."""
    lines = [
        "| outcome | object has ground-truth grasps | attempts | median width (cm) | median extent (cm) | "
        "width > 1 cm short of extent |",
        "|---|---|---|---|---|---|",
    ]
    for outcome in ("held", "dropped", "collision"):
        for labelled in (True, False, None):
            sel = [r for r in rows if r["outcome"] == outcome and r["labelled"] is labelled]
            if not sel:
                continue
            ext = [r for r in sel if r["extent"] is not None]
            short = sum(r["extent"] - r["width"] > 0.01 for r in ext)
            med_e = f"{100 * np.median([r['extent'] for r in ext]):.1f}" if ext else "/"
            lab = {True: "yes", False: "no", None: "/ (aimed at the floor)"}[labelled]
            lines.append(
                f"| {outcome} | {lab} | {len(sel)} | {100 * np.median([r['width'] for r in sel]):.1f} | "
                f"{med_e} | {short} of {len(ext)} |"
            )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ckpt", required=True)
    ap.add_argument("--objects", default="pile_test")
    ap.add_argument("--layout", default="pile")
    ap.add_argument("--rounds", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--extra", nargs="*", default=[], help="more clear overrides, e.g. min_score=0.2")
    ap.add_argument(
        "--out", type=Path, default=None, help="markdown table; every attempt goes to .json beside"
    )
    args = ap.parse_args()

    from vmfcontact.clear import OraclePolicy, compose_config, oracle_labels, prepare
    from vmfcontact.sim.clearing import run_round

    overrides = [
        f"ckpt={args.ckpt}", f"objects={args.objects}", f"layout={args.layout}", f"rounds={args.rounds}",
        f"seed={args.seed}", "out=null", *args.extra,
    ]  # fmt: skip
    cfg = compose_config(overrides)
    policy, objects, protocol = prepare(cfg)
    measured = Measured(policy, OraclePolicy(labels=oracle_labels(cfg), gripper=protocol.gripper))
    rows = []
    for r in range(args.rounds):
        n0 = len(measured.rows)
        rec = run_round(measured, objects, protocol, args.seed, r)
        for a, m in zip(rec["attempts"], measured.rows[n0:], strict=True):
            rows.append({"round": r, **a, **m})
    held = sum(r["outcome"] == "held" for r in rows)
    head = (
        f"{policy.name} on {objects.name} ({args.layout}), {args.rounds} rounds, seed {args.seed}: "
        f"{held} of {len(rows)} attempts held"
    )
    text = f"{head}\n\n{table(rows)}\n"
    print(text)
    if args.out:
        from vmfcontact.io import atomic_write_json, atomic_write_text

        atomic_write_text(args.out, f"`python benchmarks/failures.py {' '.join(overrides)}`\n\n{text}")
        atomic_write_json(args.out.with_suffix(".json"), rows, indent=1)


if __name__ == "__main__":
    main()
