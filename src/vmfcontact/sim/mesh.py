"""Meshes as unions of convex pieces: OBJ loading, validation, ray casts, surface sampling, distances.

pybullet collides a dynamic mesh body as one convex hull per shape ("o"/"g" group) of its OBJ file.
We reproduce that here, so the geometry used for ground truth, labels, rendering and physics is one and
the same: every object is a list of convex pieces in its own frame, in metres. ``write_obj`` writes the
pieces (one "o" per hull) for pybullet to load as both collision and visual shape.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from ..io import atomic_write_text

MIN_EXTENT = 0.005  # m: smaller objects are rejected as absurd
MAX_EXTENT = 0.5  # m: larger objects do not fit the 0.3 m workspace


class MeshError(ValueError):
    """A mesh file that cannot be used (bad numbers, empty, absurd size); the message names the file."""


@dataclass(frozen=True)
class ConvexPiece:
    """One convex hull. ``vertices (V,3)`` m, ``faces (F,3)`` outward-wound, ``planes (F,4)`` rows
    ``(n, d)`` with unit outward n and ``n.x + d <= 0`` inside."""

    vertices: np.ndarray
    faces: np.ndarray
    planes: np.ndarray


@dataclass(frozen=True)
class Mesh:
    """An object's geometry: convex pieces in the object frame (metres)."""

    pieces: tuple[ConvexPiece, ...]
    source: str
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)  # file-frame position of our origin (m)

    @property
    def vertices(self) -> np.ndarray:
        """All hull vertices ``(V,3)``."""
        return np.concatenate([p.vertices for p in self.pieces])

    @property
    def extent(self) -> np.ndarray:
        """Axis-aligned size ``(3,)`` in metres."""
        v = self.vertices
        return v.max(0) - v.min(0)

    def area(self) -> float:
        """Summed hull surface area, m^2."""
        return float(sum(_face_areas(p).sum() for p in self.pieces))

    def scaled(self, factor: float) -> Mesh:
        """The same mesh ``factor`` times larger about its origin (the centroid stays the origin)."""
        f = float(factor)
        if not (np.isfinite(f) and f > 0):
            raise MeshError(f"{self.source}: bad scale factor {factor!r}")
        if f == 1.0:
            return self
        pieces = tuple(
            ConvexPiece(q.vertices * f, q.faces, np.column_stack([q.planes[:, :3], q.planes[:, 3] * f]))
            for q in self.pieces
        )
        return Mesh(pieces, self.source, tuple(float(v) * f for v in self.offset))

    def digest(self) -> str:
        """A short content hash (used to name cached OBJ files)."""
        h = hashlib.sha1()
        for p in self.pieces:
            h.update(np.ascontiguousarray(p.vertices, dtype=np.float64).tobytes())
        return h.hexdigest()[:16]


def _parse_obj(path: Path) -> list[np.ndarray]:
    """Vertex arrays ``(V_i,3)`` of the shapes of an OBJ file (one per "o"/"g" group that has faces)."""
    verts: list[list[float]] = []
    groups: list[list[int]] = [[]]
    try:
        text = path.read_text(errors="replace")
    except OSError as e:
        raise MeshError(f"{path}: cannot read mesh ({e})") from e
    for line in text.splitlines():
        if line.startswith("v "):
            parts = line.split()
            try:
                verts.append([float(x) for x in parts[1:4]])
            except ValueError as e:
                raise MeshError(f"{path}: bad vertex line {line!r}") from e
        elif line.startswith(("o ", "g ")):
            if groups[-1]:
                groups.append([])
        elif line.startswith("f "):
            for tok in line.split()[1:]:
                i = int(tok.split("/")[0])
                groups[-1].append(i - 1 if i > 0 else len(verts) + i)
    v = np.asarray(verts, dtype=np.float64).reshape(-1, 3)
    if len(v) == 0:
        raise MeshError(f"{path}: mesh is empty (no vertices)")
    if not np.isfinite(v).all():
        raise MeshError(f"{path}: mesh has NaN or infinite vertices")
    out = [v[np.unique(g)] for g in groups if g]
    if not out:
        raise MeshError(f"{path}: mesh is empty (no faces)")
    return out


def _hull(points: np.ndarray) -> ConvexPiece | None:
    """Convex hull of ``points (N,3)``, or None when it is degenerate (flat, too few points)."""
    if len(points) < 4:
        return None
    try:
        h = ConvexHull(points)
    except QhullError:
        return None
    if h.volume < 1e-12:
        return None
    idx = np.unique(h.simplices)
    remap = np.full(len(points), -1)
    remap[idx] = np.arange(len(idx))
    verts = points[idx]
    faces = remap[h.simplices]
    # Wind each triangle so that its normal agrees with the facet's outward plane normal.
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    flip = np.einsum("ij,ij->i", np.cross(b - a, c - a), h.equations[:, :3]) < 0
    faces[flip] = faces[flip][:, [0, 2, 1]]
    return ConvexPiece(verts, faces.astype(np.int64), h.equations.copy())


def load_mesh(path: str | os.PathLike, scale: float | tuple[float, float, float] = 1.0) -> Mesh:
    """Load an OBJ as convex pieces (one per shape, as pybullet does), scaled to metres, and validate it.

    The object frame is the file's frame (scaled) shifted so that the origin is the volume centroid
    (``Mesh.offset`` records the shift).

    Raises ``MeshError`` naming the file for NaN/inf vertices, empty meshes, degenerate hulls and
    absurd sizes (largest extent outside [5 mm, 0.5 m] after scaling).
    """
    path = Path(path)
    s = np.broadcast_to(np.asarray(scale, dtype=np.float64), (3,))
    if not (np.isfinite(s).all() and (s > 0).all()):
        raise MeshError(f"{path}: bad scale {scale!r}")
    pieces = [_hull(g * s) for g in _parse_obj(path)]
    pieces = [p for p in pieces if p is not None]
    if not pieces:
        raise MeshError(f"{path}: mesh is empty or flat (no solid convex piece)")
    # Put the origin at the (volume-weighted) centroid: pybullet puts the centre of mass at the origin,
    # and a far-off centre of mass makes bodies rock forever.
    vol = np.array([ConvexHull(p.vertices).volume for p in pieces])
    centre = sum(w * _centroid(p) for w, p in zip(vol / vol.sum(), pieces))
    pieces = [
        ConvexPiece(
            p.vertices - centre,
            p.faces,
            np.column_stack([p.planes[:, :3], p.planes[:, 3] + p.planes[:, :3] @ centre]),
        )
        for p in pieces
    ]
    mesh = Mesh(tuple(pieces), str(path), tuple(float(x) for x in centre))
    ext = mesh.extent.max()
    if not MIN_EXTENT <= ext <= MAX_EXTENT:
        raise MeshError(
            f"{path}: absurd size, largest extent {ext:.4g} m after scale {scale!r} "
            f"(allowed {MIN_EXTENT}..{MAX_EXTENT} m)"
        )
    return mesh


def mesh_cache_dir() -> Path:
    """The per-user mesh cache: ``$VMFCONTACT_CACHE_DIR/meshes``, else ``$XDG_CACHE_HOME`` or ``~/.cache``
    ``/vmfcontact/meshes``; where that cannot be made, ``<tmp>/vmfcontact-meshes-<uid>`` (mode 0700, refused
    when another user owns it). Never a shared, world-writable folder."""
    root = os.environ.get("VMFCONTACT_CACHE_DIR")
    if root:
        base = Path(root)
    else:
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "vmfcontact"
    d = base / "meshes"
    try:
        d.mkdir(parents=True, exist_ok=True, mode=0o700)
        if os.access(d, os.W_OK | os.X_OK):
            return d
    except OSError:
        pass
    uid = os.getuid() if hasattr(os, "getuid") else os.getpid()
    d = Path(tempfile.gettempdir()) / f"vmfcontact-meshes-{uid}"
    d.mkdir(mode=0o700, exist_ok=True)
    st = d.stat()
    if hasattr(os, "getuid") and (st.st_uid != os.getuid() or st.st_mode & 0o022):
        raise MeshError(
            f"mesh cache {d} belongs to another user or is writable by others; set VMFCONTACT_CACHE_DIR"
        )
    return d


def write_obj(mesh: Mesh, directory: str | os.PathLike | None = None) -> str:
    """Write the pieces as one OBJ (one "o" per hull) into a cache directory (default :func:`mesh_cache_dir`);
    returns its path.

    The name is the content hash, the write atomic, so concurrent workers can share the cache.
    """
    directory = Path(directory) if directory else mesh_cache_dir()
    directory.mkdir(parents=True, exist_ok=True)
    out = directory / f"{mesh.digest()}.obj"
    if out.exists():
        return str(out)
    lines, offset = [], 1
    for k, p in enumerate(mesh.pieces):
        lines.append(f"o piece{k}")
        lines += [f"v {x:.7f} {y:.7f} {z:.7f}" for x, y, z in p.vertices]
        lines += [f"f {a + offset} {b + offset} {c + offset}" for a, b, c in p.faces]
        offset += len(p.vertices)
    atomic_write_text(out, "\n".join(lines) + "\n")
    return str(out)


def _centroid(p: ConvexPiece) -> np.ndarray:
    """Volume centroid of a convex piece: tetrahedra from an interior point to every face."""
    o = p.vertices.mean(0)
    a, b, c = (p.vertices[p.faces[:, i]] for i in range(3))
    vol = np.abs(np.einsum("ij,ij->i", a - o, np.cross(b - o, c - o)))
    return ((o + a + b + c) / 4 * vol[:, None]).sum(0) / vol.sum()


def _face_areas(p: ConvexPiece) -> np.ndarray:
    a, b, c = (p.vertices[p.faces[:, i]] for i in range(3))
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)


def signed_distance(mesh: Mesh, x: np.ndarray) -> np.ndarray:
    """Approximate signed distance ``(N,)`` m of points ``x (N,3)`` (object frame) to the union of pieces.

    Per piece it is the largest plane distance: exact inside a piece and on its faces, a lower bound
    outside near edges. The union takes the minimum over pieces (negative = inside).
    """
    x = np.asarray(x, dtype=np.float64)
    d = np.full(len(x), np.inf)
    for p in mesh.pieces:
        d = np.minimum(d, (x @ p.planes[:, :3].T + p.planes[:, 3]).max(1))
    return d


def sample_surface(mesh: Mesh, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Uniform samples of the outer surface: points ``(n',3)`` and outward unit normals ``(n',3)``.

    Samples that fall inside another piece (the overlap of a convex decomposition) are dropped, so
    ``n' <= n``.
    """
    tris, normals, areas, owner = [], [], [], []
    for k, p in enumerate(mesh.pieces):
        a, b, c = (p.vertices[p.faces[:, i]] for i in range(3))
        cr = np.cross(b - a, c - a)
        ar = 0.5 * np.linalg.norm(cr, axis=1)
        keep = ar > 0
        tris.append(np.stack([a, b, c], 1)[keep])
        normals.append(cr[keep] / (2 * ar[keep, None]))
        areas.append(ar[keep])
        owner.append(np.full(keep.sum(), k))
    tri, nrm, area, own = (np.concatenate(v) for v in (tris, normals, areas, owner))
    idx = rng.choice(len(area), size=n, p=area / area.sum())
    u, v = rng.random((2, n))
    fold = u + v > 1
    u[fold], v[fold] = 1 - u[fold], 1 - v[fold]
    t = tri[idx]
    pts = t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
    nr = nrm[idx]
    if len(mesh.pieces) > 1:
        inside_other = np.zeros(n, bool)
        for k, p in enumerate(mesh.pieces):
            sd = (pts @ p.planes[:, :3].T + p.planes[:, 3]).max(1)
            inside_other |= (own[idx] != k) & (sd < -1e-4)
        pts, nr = pts[~inside_other], nr[~inside_other]
    return pts, nr


def ray_cast(mesh: Mesh, origins: np.ndarray, dirs: np.ndarray) -> dict[str, np.ndarray]:
    """Exact ray casts against the union of convex pieces (object frame).

    ``origins, dirs (R,3)`` (dirs unit). Returns ``hit (R,)`` bool, ``t_in, t_out (R,)`` (m along the ray:
    first entry into and last exit from the object) and ``n_in, n_out (R,3)`` the outward normals there.
    """
    R = len(origins)
    t_in = np.full(R, np.inf)
    t_out = np.full(R, -np.inf)
    n_in = np.zeros((R, 3))
    n_out = np.zeros((R, 3))
    for p in mesh.pieces:
        nrm, off = p.planes[:, :3], p.planes[:, 3]
        num = -(origins @ nrm.T + off)  # (R,F): inside the plane where t * den <= num
        den = dirs @ nrm.T
        with np.errstate(divide="ignore", invalid="ignore"):
            t = num / den
        lower = np.where(den < -1e-12, t, -np.inf)
        upper = np.where(den > 1e-12, t, np.inf)
        parallel_out = (np.abs(den) <= 1e-12) & (num < 0)
        lo_i, up_i = lower.argmax(1), upper.argmin(1)
        lo = lower[np.arange(R), lo_i]
        up = upper[np.arange(R), up_i]
        hit = (lo <= up) & (up > 0) & ~parallel_out.any(1)
        better_in = hit & (lo < t_in)
        better_out = hit & (up > t_out)
        t_in[better_in] = lo[better_in]
        n_in[better_in] = nrm[lo_i[better_in]]
        t_out[better_out] = up[better_out]
        n_out[better_out] = nrm[up_i[better_out]]
    return {"hit": np.isfinite(t_in), "t_in": t_in, "t_out": t_out, "n_in": n_in, "n_out": n_out}
