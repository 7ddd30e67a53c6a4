"""Gather every run under a sweep directory into the paper's Table I layout (Markdown + CSV).

    python -m vmfcontact.table runs_dir=multirun/2026-01-01_00-00-00 [out=results/]

A *run directory* holds ``metrics.json`` and/or ``config.yaml`` or ``.hydra/`` (what ``train.py`` writes).
Metrics come from ``eval.json`` (``python -m vmfcontact.evaluate``) when present, else from the ``test``
section of ``metrics.json`` (which has no OOD detection). Cells: ``/`` = the metric does not apply to the
loss (as in the paper: cosine has no concentration, only the Bayesian loss has evidence), ``—`` = it
applies but the run's files lack it (or it could not be computed, e.g. no matched contacts). The best value
per column is bold in Markdown and has a ``*`` suffix in CSV (lower is better except AUROC/AUPR). Run
directories without metrics (crashed) are listed as failed, grid cells without a run as missing, and older
runs of a cell that has a newer one as superseded: nothing is dropped silently.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vmfcontact.cli import check_output_path, parse_key_values
from vmfcontact.io import atomic_write_text

__all__ = [
    "PAPER_TABLE_I",
    "paper_gap_bounds",
    "random_ausc_for_gap",
    "COLUMNS",
    "RunRow",
    "find_run_dirs",
    "read_run",
    "build_table",
    "write_table",
    "main",
]

ENCODERS = ("pointnet2", "pointnext", "spotr")  # the paper's order
LOSSES = ("cosine", "nll", "bayes")
RECONS = (False, True)
_ENCODER_CLASSES = {"PointNet2Encoder": "pointnet2", "PointNeXtEncoder": "pointnext", "SPoTrEncoder": "spotr"}


@dataclass(frozen=True)
class Column:
    key: str  # key in our rows
    header: str
    higher_is_better: bool
    applies_to: tuple[str, ...]  # losses the metric is defined for
    digits: int


# our columns: Table I's five, then OOD detection by the epistemic score (eval.json only)
COLUMNS = (
    Column("one_minus_cos", "1-cos↓", False, LOSSES, 3),
    Column("ausc_al", "AUSC AL↓", False, ("nll", "bayes"), 2),
    Column("ause_al", "AUSE AL↓", False, ("nll", "bayes"), 2),
    Column("ausc_ep", "AUSC EP↓", False, ("bayes",), 2),
    Column("ause_ep", "AUSE EP↓", False, ("bayes",), 2),
    Column("gap_al", "gap AL↑", True, ("nll", "bayes"), 2),
    Column("gap_ep", "gap EP↑", True, ("bayes",), 2),
    Column("ood_auroc_contact", "OOD AUROC contact↑", True, ("bayes",), 3),
    Column("ood_aupr_contact", "OOD AUPR contact↑", True, ("bayes",), 3),
    Column("ood_auroc_object", "OOD AUROC object↑", True, ("bayes",), 3),
    Column("ood_auroc_scene", "OOD AUROC scene↑", True, ("bayes",), 3),
    Column("ood_aupr_scene", "OOD AUPR scene↑", True, ("bayes",), 3),
)
PAPER_KEYS = ("one_minus_cos", "ausc_al", "ause_al", "ausc_ep", "ause_ep")
# the part of the random-to-oracle AUSC gap each ranking closes (metrics.sparsification's gap_closed)
GAP_KEYS = ("gap_al", "gap_ep")

# Table I of the paper (/work/shared/paper/vmf-contact.tex, \label{test}: "Baseline prediction results and
# uncertainty error"): (encoder, recon, loss) -> (1-cos, AUSC AL, AUSE AL, AUSC EP, AUSE EP); None = "/".
# AUSC/AUSE are in degrees. The tex leaves PointNeXt/cosine's AUSE EP cell empty; it is "/" like its row.
PAPER_TABLE_I: dict[tuple[str, bool, str], tuple[float | None, ...]] = {
    ("pointnet2", False, "cosine"): (0.132, None, None, None, None),
    ("pointnet2", False, "nll"): (0.117, 26.31, 4.12, None, None),
    ("pointnet2", False, "bayes"): (0.114, 26.41, 3.98, 42.8, 21.53),
    ("pointnet2", True, "cosine"): (0.127, None, None, None, None),
    ("pointnet2", True, "nll"): (0.118, 24.08, 3.77, None, None),
    ("pointnet2", True, "bayes"): (0.105, 23.63, 3.51, 41.88, 21.77),
    ("pointnext", False, "cosine"): (0.125, None, None, None, None),
    ("pointnext", False, "nll"): (0.116, 24.82, 4.07, None, None),
    ("pointnext", False, "bayes"): (0.117, 25.8, 3.74, 35.61, 13.3),
    ("pointnext", True, "cosine"): (0.122, None, None, None, None),
    ("pointnext", True, "nll"): (0.11, 22.41, 1.91, None, None),
    ("pointnext", True, "bayes"): (0.083, 22.23, 1.93, 32.54, 12.24),
    ("spotr", False, "cosine"): (0.121, None, None, None, None),
    ("spotr", False, "nll"): (0.116, 25.08, 3.21, None, None),
    ("spotr", False, "bayes"): (0.106, 21.04, 3.11, 37.8, 19.78),
    ("spotr", True, "cosine"): (0.11, None, None, None, None),
    ("spotr", True, "nll"): (0.12, 23.69, 2.97, None, None),
    ("spotr", True, "bayes"): (0.097, 21.02, 3.0, 28.45, 10.52),
}
NA, MISSING = "/", "—"


def random_ausc_for_gap(ausc: float, oracle: float, gap: float) -> float:
    """The random ranking's AUSC at which a ranking with this ``ausc`` closes ``gap`` of its gap to the
    ``oracle``'s AUSC: ``(R - ausc) / (R - oracle) = gap`` solved for R (same unit as the AUSCs; gap < 1)."""
    return (ausc - gap * oracle) / (1.0 - gap)


def paper_gap_bounds(floor_ep: float = 0.4) -> dict[tuple[str, bool, str], dict[str, float | None]]:
    """What :data:`PAPER_TABLE_I` implies for the gap fraction (``metrics.sparsification``'s ``gap_closed``).

    Read the table as this project does (AUSC/AUSE in degrees over the authors' fractions 0-0.95, ``1 - cos``
    the mean over the same errors). The oracle's AUSC is ``AUSC - AUSE``; the random ranking's is 0.95 x the
    mean angle, which :func:`~vmfcontact.metrics.max_mean_angle_deg` bounds from the mean ``1 - cos``; the
    gap fraction ``(R - AUSC) / (R - oracle)`` grows with R, so that bound bounds it. Per row with a
    concentration: ``ausc_random_max``, ``oracle_al`` / ``oracle_ep``, ``gap_al_max`` / ``gap_ep_max``
    (None where "/"), and ``ausc_random_for_floor_ep``: the random AUSC the row's epistemic gap would need to
    reach ``floor_ep`` (:func:`random_ausc_for_gap`).
    """
    from vmfcontact.metrics import default_fractions, max_mean_angle_deg  # torch: only when asked

    fractions = default_fractions()
    span = float(fractions[-1] - fractions[0])
    out: dict[tuple[str, bool, str], dict[str, float | None]] = {}
    for cell, (one_minus_cos, ausc_al, ause_al, ausc_ep, ause_ep) in PAPER_TABLE_I.items():
        if ausc_al is None or ause_al is None or one_minus_cos is None:
            continue
        r_max = span * max_mean_angle_deg(one_minus_cos)
        row: dict[str, float | None] = {"ausc_random_max": r_max}
        for kind, ausc, ause in (("al", ausc_al, ause_al), ("ep", ausc_ep, ause_ep)):
            oracle = None if ausc is None or ause is None else ausc - ause
            row[f"oracle_{kind}"] = oracle
            row[f"gap_{kind}_max"] = None if oracle is None else (r_max - ausc) / (r_max - oracle)
        row["ausc_random_for_floor_ep"] = None
        if ausc_ep is not None and ause_ep is not None:
            row["ausc_random_for_floor_ep"] = random_ausc_for_gap(ausc_ep, ausc_ep - ause_ep, floor_ep)
        out[cell] = row
    return out


@dataclass
class RunRow:
    """One run directory: its grid cell, where its numbers came from, and the numbers (None = absent)."""

    path: Path
    encoder: str | None = None
    loss: str | None = None
    recon: bool | None = None
    source: str | None = None  # "eval.json" | "metrics.json" | None (failed)
    values: dict[str, float | None] = field(default_factory=dict)
    error: str | None = None  # why the run counts as failed
    mtime: float = 0.0

    @property
    def cell(self) -> tuple[str | None, bool | None, str | None]:
        return (self.encoder, self.recon, self.loss)


def _is_run_dir(d: Path) -> bool:
    return (d / "metrics.json").is_file() or (d / "config.yaml").is_file() or (d / ".hydra").is_dir()


def find_run_dirs(runs_dir: str | Path) -> list[Path]:
    """Run directories under ``runs_dir`` (itself included), sorted; does not look inside a run directory."""
    root = Path(runs_dir)
    if not root.is_dir():
        raise FileNotFoundError(f"runs directory {root} does not exist")
    found = []
    for dirpath, dirnames, _ in os.walk(root):
        d = Path(dirpath)
        if _is_run_dir(d):
            found.append(d)
            dirnames[:] = []  # checkpoints/, plots/, wandb/ (whose files hold another config.yaml)
        else:
            dirnames[:] = sorted(n for n in dirnames if not n.startswith("."))
    return sorted(found)


def _cell_from_config(d: Path) -> tuple[str | None, str | None, bool | None]:
    """(encoder, loss, recon) from ``config.yaml`` or ``.hydra/config.yaml``; Nones where unreadable."""
    from omegaconf import OmegaConf

    for p in (d / "config.yaml", d / ".hydra" / "config.yaml"):
        if not p.is_file():
            continue
        try:
            cfg = OmegaConf.to_container(OmegaConf.load(p), resolve=False)
        except Exception:
            continue
        target = str((cfg.get("encoder") or {}).get("_target_", ""))
        encoder = _ENCODER_CLASSES.get(target.rsplit(".", 1)[-1]) or (target or None)
        loss = (cfg.get("loss") or {}).get("baseline")
        recon = cfg.get("recon")
        return encoder, loss, (bool(recon) if isinstance(recon, bool) else None)
    return None, None, None


def _num(v: Any) -> float | None:
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) else None


def read_run(d: str | Path) -> RunRow:
    """Read one run directory: eval.json if there, else metrics.json; failed (``error`` set) when neither is
    readable."""
    d = Path(d)
    row = RunRow(d)
    row.encoder, row.loss, row.recon = _cell_from_config(d)
    for name in ("eval.json", "metrics.json"):
        p = d / name
        if not p.is_file():
            continue
        try:
            data = json.loads(p.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            row.error = f"{name} is unreadable: {e}"
            continue
        c = data.get("config") or {}
        row.encoder, row.loss = c.get("encoder", row.encoder), c.get("loss", row.loss)
        row.recon = c["recon"] if isinstance(c.get("recon"), bool) else row.recon
        test = data.get("test") or {}
        row.values = {k: _num(test.get(k)) for k in PAPER_KEYS + GAP_KEYS}
        ood = data.get("ood_detection") or {}
        for kind, suffix in (("per_contact", "contact"), ("per_object", "object"), ("per_scene", "scene")):
            for metric in ("auroc", "aupr"):
                row.values[f"ood_{metric}_{suffix}"] = _num((ood.get(kind) or {}).get(metric))
        row.source, row.error, row.mtime = name, None, p.stat().st_mtime
        return row
    row.error = row.error or "no metrics.json (the run did not finish)"
    return row


def _sort_key(cell: tuple[str | None, bool | None, str | None]) -> tuple:
    e, r, loss = cell
    rank = lambda x, xs: (xs.index(x), "") if x in xs else (len(xs), str(x))  # noqa: E731
    return (rank(e, ENCODERS), rank(r, RECONS), rank(loss, LOSSES))


def _fmt(v: float | None, digits: int) -> str:
    return MISSING if v is None else f"{v:.{digits}f}"


def build_table(runs_dir: str | Path) -> dict[str, Any]:
    """Everything the table shows: ``header``, ``rows`` (cells as strings), ``best`` (row, column) pairs,
    ``failed`` / ``superseded`` run rows, ``missing`` grid cells and ``num_runs``."""
    rows = [read_run(d) for d in find_run_dirs(runs_dir)]
    ok = [r for r in rows if r.error is None]
    failed = [r for r in rows if r.error is not None]
    by_cell: dict[tuple, RunRow] = {}
    superseded = []
    for r in sorted(ok, key=lambda r: r.mtime):
        if r.cell in by_cell:
            superseded.append(by_cell[r.cell])
        by_cell[r.cell] = r  # the newest run of a cell wins
    cells = sorted(by_cell, key=_sort_key)
    missing = [
        (e, rc, loss) for e in ENCODERS for rc in RECONS for loss in LOSSES if (e, rc, loss) not in by_cell
    ]

    def value(r: RunRow, c: Column) -> float | None:
        return r.values.get(c.key) if r.loss in c.applies_to else None

    best: set[tuple[int, int]] = set()
    for j, c in enumerate(COLUMNS):
        vals = [(i, value(by_cell[cell], c)) for i, cell in enumerate(cells)]
        vals = [(i, v) for i, v in vals if v is not None]
        if vals:
            target = (max if c.higher_is_better else min)(v for _, v in vals)
            best |= {(i, j) for i, v in vals if v == target}
    header = [
        "encoder",
        "loss",
        "recon",
        *[c.header for c in COLUMNS],
        *[f"paper {c.header}" for c in COLUMNS[:5]],
        "source",
        "run",
    ]
    out_rows = []
    for _, cell in enumerate(cells):
        r = by_cell[cell]
        ours = [NA if r.loss not in c.applies_to else _fmt(r.values.get(c.key), c.digits) for c in COLUMNS]
        paper = PAPER_TABLE_I.get(cell)
        theirs = [
            NA
            if paper is not None and paper[k] is None
            else ("" if paper is None else _fmt(paper[k], c.digits))
            for k, c in enumerate(COLUMNS[:5])
        ]
        out_rows.append(
            [str(r.encoder), str(r.loss), str(r.recon).lower(), *ours, *theirs, str(r.source), str(r.path)]
        )
    return {
        "header": header,
        "rows": out_rows,
        "best": best,
        "failed": failed,
        "superseded": superseded,
        "missing": missing,
        "num_runs": len(rows),
        "runs_dir": str(runs_dir),
    }


def _marked(t: dict[str, Any], mark) -> list[list[str]]:
    """Rows with the best cells of our columns passed through ``mark``."""
    return [
        [mark(v) if (i, j - 3) in t["best"] else v for j, v in enumerate(row)]
        for i, row in enumerate(t["rows"])
    ]


def to_markdown(t: dict[str, Any]) -> str:
    """The table (best per column in bold) and the lists of failed, missing and superseded runs."""
    lines = [
        f"# Table I from {t['runs_dir']} ({t['num_runs']} run directories)",
        "",
        "| " + " | ".join(t["header"]) + " |",
        "|" + "---|" * len(t["header"]),
    ]
    lines += ["| " + " | ".join(r) + " |" for r in _marked(t, lambda v: f"**{v}**")]
    lines += [
        "",
        f"`/` = not applicable to the loss, `{MISSING}` = missing in the run's files; best of ours in bold. "
        "AUSC/AUSE in degrees (angular error of the predicted baseline), test split; OOD columns by the "
        "epistemic score -log evidence (eval.json only). `paper` = the paper's Table I.",
    ]
    lines += ["", f"## Failed runs ({len(t['failed'])})"] + [f"- {r.path}: {r.error}" for r in t["failed"]]
    lines += [
        "",
        f"## Missing grid cells ({len(t['missing'])} of {len(ENCODERS) * len(LOSSES) * len(RECONS)})",
    ]
    lines += [f"- {e} loss={loss} recon={str(rc).lower()}" for e, rc, loss in t["missing"]]
    if t["superseded"]:
        lines += [
            "",
            f"## Superseded runs ({len(t['superseded'])}; a newer run of the same cell is in the table)",
        ]
        lines += [f"- {r.path}" for r in t["superseded"]]
    return "\n".join(lines) + "\n"


def to_csv(t: dict[str, Any]) -> str:
    """One line per run (best values with a ``*`` suffix), then failed and missing rows; a ``status``
    column."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["status", *t["header"]])
    empty = [""] * (len(t["header"]) - 5)
    for row in _marked(t, lambda v: f"{v}*"):
        w.writerow(["ok", *row])
    for r in t["failed"]:
        recon = "" if r.recon is None else str(r.recon).lower()
        w.writerow(["failed", str(r.encoder or ""), str(r.loss or ""), recon, *empty, r.error, str(r.path)])
    for e, rc, loss in t["missing"]:
        w.writerow(["missing", e, loss, str(rc).lower(), *empty, "", ""])
    return buf.getvalue()


def write_table(runs_dir: str | Path, out: str | Path | None = None) -> tuple[str, dict[str, Any]]:
    """Build the table of ``runs_dir``; write ``table.md`` and ``table.csv`` into ``out`` (default runs_dir).

    Returns (the Markdown, :func:`build_table`'s dict).
    """
    t = build_table(runs_dir)
    out_dir = Path(out) if out is not None else Path(runs_dir)
    md = to_markdown(t)
    atomic_write_text(out_dir / "table.md", md)
    atomic_write_text(out_dir / "table.csv", to_csv(t))
    return md, t


def main(argv: list[str] | None = None) -> str:
    """CLI: ``python -m vmfcontact.table runs_dir=DIR [out=DIR]``; prints the Markdown."""
    args = parse_key_values(
        sys.argv[1:] if argv is None else argv,
        ("runs_dir", "out"),
        ("runs_dir",),
        "python -m vmfcontact.table runs_dir=DIR [out=DIR]",
    )
    try:
        if "out" in args:
            out = Path(args["out"])
            if out.exists() and not out.is_dir():
                raise ValueError(f"out={out} is a file; give a directory for table.md and table.csv")
            check_output_path(out / "table.md", "out")
        md, _ = write_table(args["runs_dir"], args.get("out"))
    except (OSError, ValueError) as e:
        raise SystemExit(f"[vmfcontact.table] error: {e}") from e
    print(md)
    return md


if __name__ == "__main__":
    main()
