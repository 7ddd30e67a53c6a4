"""How much of the sparsification gap do the paper's own rankings close? Its Table I beside our runs.

    python benchmarks/paper_gaps.py [--runs results/cpu_runs/cpu results/cpu_runs/cpu_stop32]

The paper's Table I gives, per encoder and loss, the mean ``1 - cos`` of the baseline and AUSC/AUSE of the
aleatoric (AL) and epistemic (EP) rankings, but not the random ranking's AUSC that the gap fraction
(``vmfcontact.metrics.sparsification``'s ``gap_closed``) needs. Its AUSC and AUSE give the oracle's AUSC
(AUSC - AUSE; the AL and EP columns of a row agree on it within 0.25 deg, PointNet++ within 1.2), and its
mean ``1 - cos`` bounds the mean angular error (``metrics.max_mean_angle_deg``), hence the random AUSC (0.95 x
the mean, the authors' fractions 0-0.95). The gap fraction grows with the random AUSC, so the table bounds
each ranking's gap fraction from above (``vmfcontact.table.paper_gap_bounds``). The reading assumed:
AUSC/AUSE in degrees, over the same matched contacts as ``1 - cos``.

Printed per row: the bound on the random AUSC, the oracle, the upper bounds on the AL and EP gap fractions,
and the random AUSC (deg) the EP ranking would need to close 0.4 of its gap. Below, the same columns for each
``--runs`` directory's ``eval.json`` (exact there: it has the random AUSC).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from vmfcontact.metrics import max_mean_angle_deg
from vmfcontact.table import PAPER_TABLE_I, paper_gap_bounds, random_ausc_for_gap


def _f(x: float | None, digits: int = 2, prefix: str = "") -> str:
    return "/" if x is None else f"{prefix}{x:.{digits}f}"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", nargs="*", default=["results/cpu_runs/cpu", "results/cpu_runs/cpu_stop32"])
    ap.add_argument("--floor-ep", type=float, default=0.4)
    args = ap.parse_args(argv)

    print(
        "| source | row | 1-cos | mean angle (deg) | random AUSC | oracle AUSC | gap AL | gap EP |"
        f" random AUSC for EP gap {args.floor_ep} |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for (encoder, recon, loss), b in paper_gap_bounds(args.floor_ep).items():
        c = PAPER_TABLE_I[(encoder, recon, loss)][0]
        name = f"{encoder}{' + recon' if recon else ''}, {loss}"
        print(
            f"| paper (upper bounds) | {name} | {c:.3f} | <= {max_mean_angle_deg(c):.1f} |"
            f" <= {b['ausc_random_max']:.2f} | {b['oracle_al']:.2f} | {_f(b['gap_al_max'], prefix='<= ')} |"
            f" {_f(b['gap_ep_max'], prefix='<= ')} | {_f(b['ausc_random_for_floor_ep'], 1)} |"
        )
    for run in args.runs:
        path = Path(run) / "eval.json"
        if not path.exists():
            print(f"| {run} | (no eval.json: python -m vmfcontact.evaluate run_dir={run}) |||||||")
            continue
        t = json.loads(path.read_text())["test"]
        oracle = t["ausc_al"] - t["ause_al"]
        random = random_ausc_for_gap(t["ausc_al"], oracle, t["gap_al"])  # exact: the gap was computed from it
        need = None
        if t.get("ausc_ep") is not None:
            need = random_ausc_for_gap(t["ausc_ep"], t["ausc_ep"] - t["ause_ep"], args.floor_ep)
        print(
            f"| {run} | test split | {t['one_minus_cos']:.3f} | {t['angle_deg']:.1f} | {random:.2f} |"
            f" {oracle:.2f} | {_f(t.get('gap_al'))} | {_f(t.get('gap_ep'))} | {_f(need, 1)} |"
        )


if __name__ == "__main__":
    main()
