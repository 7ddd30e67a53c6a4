"""What a wider placement costs a perfect learner: the oracle's ground-truth grasps executed with their widths
plus an offset, as ``GraspPredictor``'s ``width_offset`` widens the model's (the hand centred half the offset
further along the baseline, beyond the contact).

    python benchmarks/oracle_offset.py --objects blobs everyday --offsets 0,0.01 --rounds 40
    python benchmarks/oracle_offset.py --objects pile_test --offsets 0,0.005,0.01,0.02 --out results/x

Every run is the clear CLI's oracle with its defaults (``python -m vmfcontact.clear policy=oracle objects=...
layout=... rounds=... seed=...``: the same scenes as ``benchmarks/clearing.py``); only the grasp it draws is
re-placed with ``min(width + offset, the hand's opening)``. Offset 0 is the oracle itself. A model whose
success changes with the offset while the oracle's does not is limited by its own grasps (their widths,
directions, contacts), not by where the offset puts the hand. Each run writes
``<out>/oracle_<objects>_<layout>_<offset>.json`` (its rounds and attempts) and is skipped when that file
holds a run of this offset that the clear CLI's stale check accepts as current (the script resumes); the
table goes to ``<out>/table.md``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from vmfcontact.clear import compose_config, prepare, rate_cells, stale_reason
from vmfcontact.io import atomic_write_json, atomic_write_text

ROOT = Path(__file__).resolve().parents[1]


class OffsetOracle:
    """The clear CLI's oracle whose drawn grasp is widened by ``offset`` metres (capped at the hand's
    opening) and re-placed: the same contact, baseline and approach, the hand's origin ``offset / 2`` further
    along the baseline."""

    def __init__(self, oracle, offset: float) -> None:
        if not (np.isfinite(offset) and 0.0 <= offset < oracle.gripper.max_width):
            raise ValueError(f"offset must be in [0, {oracle.gripper.max_width}) m, got {offset!r}")
        self.oracle, self.offset = oracle, float(offset)
        # named as the model's rankings are ("model[score]"): the stale check reads the policy before "["
        self.gripper, self.name = oracle.gripper, f"oracle[width+{offset:g}m]"

    def propose(self, obs, rng):
        from vmfcontact.grasp import Grasps

        pick = self.oracle.propose(obs, rng)
        if pick is None or self.offset == 0.0:
            return pick
        widths = np.minimum(pick.widths + self.offset, self.gripper.max_width)
        return Grasps.from_arrays(
            pick.contacts, pick.baselines, pick.approaches, widths, pick.scores, pick.object_ids,
            depth=self.gripper.depth,
        )  # fmt: skip


def overrides(objects: str, layout: str, rounds: int, seed: int) -> list[str]:
    """The clear CLI's command for the oracle these runs widen."""
    return ["policy=oracle", f"objects={objects}", f"layout={layout}", f"rounds={rounds}", f"seed={seed}"]


def run(objects: str, layout: str, offset: float, rounds: int, seed: int) -> dict:
    """One clearing run of the offset oracle; the clear CLI's result dict plus ``offset``."""
    from vmfcontact.sim.clearing import run_clearing

    cfg = compose_config(overrides(objects, layout, rounds, seed))
    oracle, object_set, protocol = prepare(cfg)
    res = run_clearing(OffsetOracle(oracle, offset), object_set, protocol, rounds, seed, None, False)
    res.pop("frames", None)
    # what the clear CLI records beside run_clearing's result, for its stale check
    return {**res, "offset": offset, "gripper": protocol.gripper.name, "objects_config": cfg["objects"]}


def stored(path: Path, offset: float, clear: list[str]) -> dict | None:
    """The run in ``path`` when it is of this ``offset`` and what the clear command ``clear`` runs today
    (``vmfcontact.clear.stale_reason``: scenes, protocol, simulation, hand); else None: it is run again."""
    try:
        res = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if res.get("offset") != offset:
        return None
    why = stale_reason(res, clear)
    if why:
        print(f"[oracle_offset] {path.name} is run again: {why}", file=sys.stderr)
        return None
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--objects", nargs="+", default=["blobs", "everyday"])
    ap.add_argument("--layout", default="pile", choices=["pile", "packed"])
    ap.add_argument("--offsets", default="0,0.01", help="comma-separated, metres")
    ap.add_argument("--rounds", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=ROOT / "results/oracle_offset")
    args = ap.parse_args()
    try:
        offsets = [float(x) for x in args.offsets.split(",")]
    except ValueError:
        ap.error(f"--offsets must be comma-separated numbers (m), got {args.offsets!r}")
    if args.rounds < 1:
        ap.error("--rounds must be >= 1")
    args.out.mkdir(parents=True, exist_ok=True)
    lines = [
        f"Oracle with widened grasps, {args.rounds} rounds x 5 objects ({args.layout}), seed {args.seed}; "
        "rates in % with 95% Wilson intervals\n",
        "| objects | offset (mm) | success % | clearing % | attempts | held / dropped / collision |",
        "|---|---|---|---|---|---|",
    ]
    for objects in args.objects:
        for offset in offsets:
            path = args.out / f"oracle_{objects}_{args.layout}_{offset:g}.json"
            res = stored(path, offset, overrides(objects, args.layout, args.rounds, args.seed))
            if res is None:
                print(f"[oracle_offset] {objects} ({args.layout}), offset {offset:g} m", file=sys.stderr)
                try:
                    res = run(objects, args.layout, offset, args.rounds, args.seed)
                except ValueError as e:
                    raise SystemExit(f"[oracle_offset] error: {e}") from e
                atomic_write_json(path, res, indent=1)
            lines.append(f"| {objects} | {1000 * offset:g} | {rate_cells(res)} |")
    text = "\n".join(lines) + "\n"
    atomic_write_text(args.out / "table.md", text)
    print(text)


if __name__ == "__main__":
    main()
