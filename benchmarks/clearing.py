"""Clearing success of a checkpoint next to the scripted oracle and random grasps, on the same scenes.

    python benchmarks/clearing.py --ckpt results/cpu_runs/cpu/checkpoints/last.ckpt --rounds 40
    python benchmarks/clearing.py --ckpt CKPT --settings everyday:pile,blobs:pile --policies model,oracle
    python benchmarks/clearing.py --ckpt CKPT --gripper robotiq_2f85 --out results/grippers/robotiq_2f85
    python benchmarks/clearing.py --compare A.json B.json [C.json D.json ...]   # B minus A, paired by round
    python benchmarks/clearing.py --compare A.json B.json C.json D.json --pooled  # and over all the pairs

Every run is ``python -m vmfcontact.clear`` with its defaults (640x480 noisy view, collision check on,
grasp drawn among the 10 best by score) and ``rounds`` x 5 objects, seed 0: round r is the same scene for
every policy. Each run writes ``<out>/clear_<policy>_<objects>_<layout>.json`` and is skipped when that
file exists and was run with the same protocol and options (the script resumes; one that was not stops it,
naming the difference); the table (success and clearing rates with 95% Wilson intervals) goes
to ``<out>/table.md``: this call's runs first, then every other ``clear_*.json`` in ``<out>`` (those of
earlier calls, with their rounds and seed where they differ).

``--compare`` pairs stored runs of the same objects, layout and seed round by round
(:func:`vmfcontact.clear.paired_difference`): the second of each pair minus the first, clearing and success in
points with 95% bootstrap intervals over the rounds and the p of a test that swaps the runs within rounds.
``--pooled`` adds a row over all the pairs (e.g. a table's settings): the rates pooled over their rounds, each
pair's rounds resampled within that pair.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from vmfcontact.clear import paired_difference, rate_cells, stored_or_run
from vmfcontact.io import atomic_write_text

ROOT = Path(__file__).resolve().parents[1]


def out_path(out: Path, policy: str, objects: str, layout: str) -> Path:
    return out / f"clear_{policy}_{objects}_{layout}.json"


def run(out: Path, policy: str, objects: str, layout: str, args: argparse.Namespace) -> dict:
    path = out_path(out, policy, objects, layout)
    how = [f"ckpt={args.ckpt}"] if policy == "model" else [f"policy={policy}"]
    if args.gripper:  # the scripted policies' hand; for the model a check against its checkpoint's
        how.append(f"gripper={args.gripper}")
    overrides = [
        *how,
        f"objects={objects}",
        f"layout={layout}",
        f"rounds={args.rounds}",
        f"seed={args.seed}",
        f"out={path}",
        "progress=false",
        *args.extra,
    ]
    return stored_or_run(path, overrides, "clearing", cwd=ROOT)  # a stored run only when it is current


def compare(files: list[str], pooled: bool = False) -> str:
    """A markdown table of :func:`paired_difference` for each pair of stored runs (A B [C D ...]); with
    ``pooled`` a last row over all the pairs' rounds (each pair's rounds resampled within the pair)."""
    if len(files) % 2:
        raise SystemExit(f"--compare takes pairs of runs (A B [C D ...]), got {len(files)} files")
    lines = [
        "| A | B | rounds (same outcome) | clearing, B - A (points, 95% CI; swap test p) | success, B - A |",
        "|---|---|---|---|---|",
    ]
    cell = lambda v: f"{v[0]:+.1f} ({v[1]:+.1f} to {v[2]:+.1f}; p {v[3]:.2f})"  # noqa: E731
    row = lambda fa, fb, d: (  # noqa: E731
        f"| {fa} | {fb} | {d['rounds']} ({d['same']}) | {cell(d['clearing'])} | {cell(d['success'])} |"
    )
    runs = []
    for fa, fb in zip(files[::2], files[1::2]):
        try:
            runs.append([json.loads(Path(f).read_text()) for f in (fa, fb)])
            d = paired_difference(*runs[-1])
        except (OSError, json.JSONDecodeError, KeyError, ValueError) as e:
            raise SystemExit(f"--compare {fa} {fb}: {type(e).__name__}: {e}") from None
        lines.append(row(fa, fb, d))
    if pooled:
        d = paired_difference([a for a, _ in runs], [b for _, b in runs])
        lines.append(row(f"pooled: the {len(runs)} A runs", f"the {len(runs)} B runs", d))
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--compare", nargs="+", metavar="JSON", help="pairs of stored runs: B minus A, paired by round"
    )
    ap.add_argument(
        "--pooled", action="store_true", help="with --compare: a last row over all the pairs' rounds"
    )
    ap.add_argument("--ckpt", help="the model's checkpoint (needed with policy model)")
    ap.add_argument("--rounds", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--gripper", default=None, help="conf/gripper option (default: the checkpoint's / franka)"
    )
    ap.add_argument("--settings", default="everyday:pile,blobs:pile,everyday:packed,blobs:packed")
    ap.add_argument("--policies", default="model,oracle,random")
    ap.add_argument("--out", type=Path, default=ROOT / "results/cpu")
    ap.add_argument(
        "--extra", action="append", default=[], help="extra clear overrides, e.g. collision_check=false"
    )
    args = ap.parse_args()
    if args.compare:
        print(compare(args.compare, args.pooled))
        return
    if "model" in args.policies.split(",") and not args.ckpt:
        ap.error("--ckpt is needed for policy model")
    args.out.mkdir(parents=True, exist_ok=True)
    lines = [
        f"Clearing, {args.rounds} rounds x 5 objects, seed {args.seed}; rates in % with 95% Wilson "
        "intervals\n",
        "| objects | layout | policy | success % | clearing % | attempts | held / dropped / collision |",
        "|---|---|---|---|---|---|---|",
    ]
    ran = {}
    for setting in args.settings.split(","):
        objects, layout = setting.split(":")
        for policy in args.policies.split(","):
            ran[out_path(args.out, policy, objects, layout)] = run(args.out, policy, objects, layout, args)
    # then the runs of earlier calls into the same folder, so that no call's rows are lost from the table
    earlier = []
    for f in sorted(set(args.out.glob("clear_*.json")) - set(ran)):
        try:
            r = json.loads(f.read_text())
            if not isinstance(r, dict) or not {"outcomes", "successes", "attempts"} <= set(r):
                raise ValueError("not a clear result")
            earlier.append(r)
        except (OSError, ValueError) as e:  # left as it is, out of the table
            print(f"[clearing] {f} left out of the table: {e}", file=sys.stderr)
    for r in [*ran.values(), *earlier]:
        policy = r["policy"]
        if any(k in r and r[k] != v for k, v in (("rounds", args.rounds), ("seed", args.seed))):
            policy += f" ({r.get('rounds')} rounds, seed {r.get('seed')})"
        lines.append(f"| {r['objects']} | {r['layout']} | {policy} | {rate_cells(r)} |")
    table = "\n".join(lines)
    atomic_write_text(args.out / "table.md", table + "\n")
    print(table)


if __name__ == "__main__":
    main()
