"""Header checks for point-cloud files, before open3d reads them (it pads a short file with zeros, silently).

:func:`check_cloud_file` parses a ``.ply`` or ``.pcd`` header and compares the points it announces with the
data the file holds; a short read raises ``ValueError`` naming the file and both counts.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["check_cloud_file", "check_ply", "check_pcd"]

_PLY_SIZES = {
    "char": 1,
    "uchar": 1,
    "int8": 1,
    "uint8": 1,
    "short": 2,
    "ushort": 2,
    "int16": 2,
    "uint16": 2,
    "int": 4,
    "uint": 4,
    "int32": 4,
    "uint32": 4,
    "float": 4,
    "float32": 4,
    "double": 8,
    "float64": 8,
}
_MAX_HEADER = 1 << 16


def _header(path: Path, end: bytes) -> tuple[list[str], int]:
    """The header's lines (up to and including the one starting with ``end``) and its length in bytes."""
    with open(path, "rb") as f:
        head = f.read(_MAX_HEADER)
    lines, pos = [], 0
    while True:
        nl = head.find(b"\n", pos)
        if nl < 0:
            raise ValueError(f"{path}: truncated or not a point-cloud file (no complete header)")
        line = head[pos:nl].decode("ascii", "replace").strip()
        lines.append(line)
        pos = nl + 1
        if line.startswith(end.decode()):
            return lines, pos


def _count_data_lines(path: Path, offset: int) -> int:
    with open(path, "rb") as f:
        f.seek(offset)
        return sum(1 for line in f if line.strip())


def _short(path: Path, announced: int, found: int) -> ValueError:
    return ValueError(
        f"{path}: truncated point-cloud file: the header announces {announced} points, the file holds {found}"
    )


def check_ply(path: str | os.PathLike) -> int:
    """The vertex count of a ``.ply`` file, checked against its data (ascii: lines; binary: bytes)."""
    path = Path(path)
    lines, start = _header(path, b"end_header")
    if not lines or lines[0] != "ply":
        raise ValueError(f"{path}: not a PLY file (first line {lines[0][:20]!r})")
    fmt = next((ln.split()[1] for ln in lines if ln.startswith("format ") and len(ln.split()) > 1), None)
    elements: list[list] = []  # [name, count, row bytes or None (list property)]
    for ln in lines:
        w = ln.split()
        try:
            if w[:1] == ["element"]:
                elements.append([w[1], int(w[2]), 0])
            elif w[:1] == ["property"] and elements:
                elements[-1][2] = (
                    None if w[1] == "list" or elements[-1][2] is None else elements[-1][2] + _PLY_SIZES[w[1]]
                )
        except (IndexError, KeyError, ValueError) as e:
            raise ValueError(f"{path}: malformed PLY header line {ln!r}") from e
    vertex = next((e for e in elements if e[0] == "vertex"), None)
    if vertex is None:
        raise ValueError(f"{path}: the PLY header has no vertex element")
    n = vertex[1]
    before = elements[: elements.index(vertex)]
    if fmt == "ascii":
        skip = sum(e[1] for e in before)
        found = max(0, min(n, _count_data_lines(path, start) - skip))
    elif fmt in ("binary_little_endian", "binary_big_endian"):
        if vertex[2] is None or any(e[2] is None for e in before):
            return n  # variable-length rows before/in the vertices: no size check
        offset = start + sum(e[1] * e[2] for e in before)
        found = max(0, min(n, (path.stat().st_size - offset) // max(1, vertex[2])))
    else:
        raise ValueError(f"{path}: unknown PLY format {fmt!r}")
    if found < n:
        raise _short(path, n, found)
    return n


def check_pcd(path: str | os.PathLike) -> int:
    """The point count of a ``.pcd`` file, checked against its data (ascii and binary; compressed:
    unchecked).
    """
    path = Path(path)
    lines, start = _header(path, b"DATA")
    fields = {ln.split()[0]: ln.split()[1:] for ln in lines if ln and not ln.startswith("#")}
    try:
        n = (
            int(fields["POINTS"][0])
            if "POINTS" in fields
            else int(fields["WIDTH"][0]) * int(fields["HEIGHT"][0])
        )
        data = fields["DATA"][0]
        sizes, counts = (
            [int(s) for s in fields["SIZE"]],
            [int(c) for c in fields.get("COUNT", ["1"] * len(fields["SIZE"]))],
        )
    except (KeyError, IndexError, ValueError) as e:
        raise ValueError(f"{path}: malformed PCD header ({type(e).__name__}: {e})") from e
    if data == "ascii":
        found = min(n, _count_data_lines(path, start))
    elif data == "binary":
        found = min(n, (path.stat().st_size - start) // max(1, sum(s * c for s, c in zip(sizes, counts))))
    else:
        return n
    if found < n:
        raise _short(path, n, found)
    return n


def check_cloud_file(path: str | os.PathLike) -> int:
    """The point count a ``.ply`` / ``.pcd`` header announces, after checking the file holds that many."""
    ext = Path(path).suffix.lower()
    return check_ply(path) if ext == ".ply" else check_pcd(path)
