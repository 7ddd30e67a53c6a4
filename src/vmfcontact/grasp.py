"""Grasps, low in the stack: the gripper, the pose convention, the one ``Grasps`` type, ground-truth matching.

A contact grasp is ``(c, b, a, w)``: contact point c (metres), unit baseline b from c towards the opposite
contact, unit approach a perpendicular to b (from the hand towards the object), and width w (metres).

Pose convention (Contact-GraspNet): a gripper pose ``(4, 4)`` (gripper to world) has rotation columns
``[b, a x b, a]`` and origin ``c + (w/2) b - depth a`` (:func:`contact_grasp_to_pose`); the simulated hand
(:mod:`vmfcontact.sim.gripper`) has the same origin and axes ``[b x a, b, a]`` (:func:`hand_pose`,
:func:`hand_pose_from_grasp_pose`). Approaches are swept about the baseline in one frame
(:func:`approach_frame`), from which the label sampler draws and the model's bins are built.

Every gripper constant is read from a :class:`~vmfcontact.gripper.Gripper` (the Franka hand:
:data:`~vmfcontact.gripper.FRANKA`, re-exported here).
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from vmfcontact.distributions.posterior import Posterior
from vmfcontact.gripper import FRANKA, Gripper
from vmfcontact.io import atomic_open
from vmfcontact.ops import knn

__all__ = [
    "Gripper",
    "FRANKA",
    "approach_frame",
    "approach_bins",
    "contact_grasp_to_pose",
    "pose_to_contact_grasp",
    "hand_pose",
    "hand_pose_from_grasp_pose",
    "Grasps",
    "RANKINGS",
    "check_fraction",
    "GraspTargets",
    "match_grasps",
    "consistent_candidates",
    "match_to_ground_truth",
]


# --- the pose convention --------------------------------------------------------------------------


def approach_frame(baseline: Tensor, vertical_threshold: float = 0.999) -> tuple[Tensor, Tensor]:
    """The frame in which approaches are swept about a baseline: ``(side, down)``, each ``(..., 3)`` unit.

    baseline: ``(..., 3)`` unit. ``down`` is world -z projected onto the plane perpendicular to b (the most
    downward approach); ``side = down x b`` is horizontal. Approaches ``cos(t) side + sin(t) down`` for
    t in [0, 180] degrees cover every approach that points down or sideways (from the hand above the
    table towards the object), the only ones a hand above a table can take. This is the one convention
    for approaches in the project: the label sampler draws its approaches from it and
    :func:`approach_bins` builds the bins from it, so every stored label lies within half a bin step of a
    bin of its own baseline. For b and -b the frame gives the same down and the opposite side (the bins
    of the two contacts of a pair are the same set in reverse order). Where ``|b_z| > vertical_threshold``
    every perpendicular is horizontal; ``down`` is then world +x projected (any fixed choice works).
    """
    b = F.normalize(baseline, dim=-1)
    ref = torch.zeros_like(b)
    vertical = b[..., 2].abs() > vertical_threshold
    ref[..., 2] = torch.where(vertical, 0.0, -1.0).to(b.dtype)
    ref[..., 0] = torch.where(vertical, 1.0, 0.0).to(b.dtype)
    down = F.normalize(ref - (ref * b).sum(-1, keepdim=True) * b, dim=-1)
    side = torch.linalg.cross(down, b, dim=-1)
    return side, down


def approach_bins(baseline: Tensor, num_bins: int = 19, max_angle: float = math.pi) -> Tensor:
    """Candidate approach directions ``(..., T, 3)``: ``cos(t) side + sin(t) down`` (:func:`approach_frame`)
    for ``t = linspace(0, max_angle, num_bins)`` (0, 10, ..., 180 degrees by default): from horizontal on
    one side, through straight down, to horizontal on the other. baseline: ``(..., 3)`` unit; every bin is
    a unit vector perpendicular to it."""
    side, down = approach_frame(baseline)
    theta = torch.linspace(0.0, max_angle, num_bins, dtype=baseline.dtype, device=baseline.device)
    return torch.cos(theta)[:, None] * side.unsqueeze(-2) + torch.sin(theta)[:, None] * down.unsqueeze(-2)


def contact_grasp_to_pose(
    contact: Tensor, baseline: Tensor, approach: Tensor, width: Tensor, depth: float = FRANKA.depth
) -> Tensor:
    """6-DoF gripper poses ``(..., 4, 4)`` (gripper to world) from contact grasps.

    contact ``(..., 3)`` m; baseline, approach ``(..., 3)`` (approach is re-orthogonalised to the baseline);
    width ``(...)`` m. Rotation columns ``[b, a x b, a]``; translation ``c + (w/2) b - depth a``.
    """
    b = F.normalize(baseline, dim=-1)
    a = F.normalize(approach - (approach * b).sum(-1, keepdim=True) * b, dim=-1)
    rot = torch.stack([b, torch.linalg.cross(a, b, dim=-1), a], dim=-1)
    t = contact + 0.5 * width.unsqueeze(-1) * b - depth * a
    pose = torch.zeros(contact.shape[:-1] + (4, 4), dtype=contact.dtype, device=contact.device)
    pose[..., :3, :3] = rot
    pose[..., :3, 3] = t
    pose[..., 3, 3] = 1.0
    return pose


def pose_to_contact_grasp(
    pose: Tensor, width: Tensor, depth: float = FRANKA.depth
) -> tuple[Tensor, Tensor, Tensor]:
    """Inverse of :func:`contact_grasp_to_pose`: ``(contact, baseline, approach)``, each ``(..., 3)``."""
    b, a = pose[..., :3, 0], pose[..., :3, 2]
    c = pose[..., :3, 3] - 0.5 * width.unsqueeze(-1) * b + depth * a
    return c, b, a


def hand_pose(
    contact: np.ndarray, baseline: np.ndarray, approach: np.ndarray, width: float, depth: float = FRANKA.depth
) -> tuple[np.ndarray, np.ndarray]:
    """Simulated-hand rotation ``(3,3)`` (columns ``[b x a, b, a]``) and position ``(3,)`` m,
    ``c + (w/2) b - depth a``, for one contact grasp (approach re-orthogonalised)."""
    b = baseline / np.linalg.norm(baseline)
    a = approach - np.dot(approach, b) * b
    a /= np.linalg.norm(a)
    R = np.stack([np.cross(b, a), b, a], 1)
    t = contact + 0.5 * width * b - depth * a
    return R, t


def hand_pose_from_grasp_pose(pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hand rotation ``(3,3)`` and position ``(3,)`` of a Contact-GraspNet gripper pose ``(4,4)`` (columns
    ``[b, a x b, a]``, :func:`contact_grasp_to_pose`): same origin, axes ``[b x a, b, a]``."""
    R = np.asarray(pose, dtype=np.float64)[:3, :3]
    return np.stack([-R[:, 1], R[:, 0], R[:, 2]], 1), np.asarray(pose, dtype=np.float64)[:3, 3].copy()


# --- grasps ---------------------------------------------------------------------------------------

RANKINGS = ("score", "certainty", "expected")
# earlier names of a ranking, still accepted (with a FutureWarning): "uncertainty" ranked by certainty
RANKING_ALIASES = {"uncertainty": "certainty"}
EXPECTED_TOLERANCE_DEG = 15.0  # sort=expected: the baseline error a grasp is taken to tolerate


def check_fraction(fraction: Any, name: str = "fraction") -> float:
    """``fraction`` as a float when it is a number in (0, 1] (not a bool); else a ValueError naming
    ``name``."""
    number = isinstance(fraction, (int, float)) and not isinstance(fraction, bool)
    if not (number and 0.0 < fraction <= 1.0):
        raise ValueError(f"{name} must be a number in (0, 1], got {fraction!r}")
    return float(fraction)


def ranking(by: str) -> str:
    """The ranking named ``by``, one of :data:`RANKINGS`; an earlier name (:data:`RANKING_ALIASES`) gives
    its current one with a FutureWarning; anything else a ValueError."""
    if by in RANKING_ALIASES:
        new = RANKING_ALIASES[by]
        warnings.warn(f"ranking {by!r} is now called {new!r}", FutureWarning, stacklevel=3)
        return new
    if by not in RANKINGS:
        raise ValueError(f"unknown ranking {by!r}; use one of {RANKINGS}")
    return by


@dataclass
class Grasps(Posterior):
    """G contact grasps (numpy, world frame, metres), one per contact candidate unless filtered.

    poses ``(G, 4, 4)`` gripper to world (rotation columns ``[b, a x b, a]``, origin the gripper's
    ``depth`` behind the baseline; Franka: 0.1034 m); contacts, baselines, approaches ``(G, 3)``; widths
    ``(G,)`` m; scores ``(G,)`` in [0, 1];
    kappa ``(G,)`` likelihood concentration (aleatoric: low = uncertain); log_evidence ``(G,)`` log m
    (epistemic: low = unfamiliar) and posterior_kappa ``(G,)`` k' (total) — NaN for models without a flow;
    point_index ``(G,)`` the index of each contact in the input cloud (-1: none); object_ids ``(G,)`` the
    object each grasp is on (an index into the scene's objects; -1: unknown, e.g. a model's grasps).

    Ground-truth labels (:func:`vmfcontact.sim.labels.label_grasps`, :meth:`stack`), scripted policies
    (:meth:`from_arrays`) and the model (:class:`vmfcontact.predict.GraspPredictor`) all give this type.
    """

    poses: np.ndarray
    contacts: np.ndarray
    baselines: np.ndarray
    approaches: np.ndarray
    widths: np.ndarray
    scores: np.ndarray
    kappa: np.ndarray
    log_evidence: np.ndarray
    posterior_kappa: np.ndarray
    point_index: np.ndarray
    object_ids: np.ndarray

    def __len__(self) -> int:
        return len(self.scores)

    @staticmethod
    def from_arrays(
        contacts: np.ndarray,
        baselines: np.ndarray,
        approaches: np.ndarray,
        widths: np.ndarray,
        scores: np.ndarray | None = None,
        object_ids: np.ndarray | None = None,
        depth: float = FRANKA.depth,
    ) -> Grasps:
        """Grasps from contact-grasp arrays ``(G, 3)`` x 3 and widths ``(G,)`` (e.g. ground truth or a
        scripted policy): baselines normalised, approaches re-orthogonalised (the poses' z axes; origins
        ``depth`` m behind the baseline, the gripper's); scores default to 1, the uncertainty fields are NaN,
        point_index and (by default) object_ids are -1."""
        t = lambda x: torch.as_tensor(np.asarray(x, dtype=np.float64).copy())  # noqa: E731
        c, b, a, w = (
            t(contacts).reshape(-1, 3),
            t(baselines).reshape(-1, 3),
            t(approaches).reshape(-1, 3),
            t(widths).reshape(-1),
        )
        poses = contact_grasp_to_pose(c, b, a, w, depth)
        g = len(w)
        nan = np.full(g, np.nan)
        return Grasps(
            poses=poses.numpy(),
            contacts=c.numpy(),
            baselines=torch.nn.functional.normalize(b, dim=-1).numpy(),
            approaches=poses[:, :3, 2].numpy(),
            widths=w.numpy(),
            scores=np.ones(g) if scores is None else np.asarray(scores, dtype=np.float64).reshape(g),
            kappa=nan.copy(),
            log_evidence=nan.copy(),
            posterior_kappa=nan.copy(),
            point_index=np.full(g, -1, dtype=np.int64),
            object_ids=_ids(object_ids, g),
        )

    @staticmethod
    def stack(rows: list[tuple], depth: float = FRANKA.depth) -> Grasps:
        """Grasps from rows ``(contact (3,), baseline (3,), approach (3,), width, score, object_id)`` (the
        label sampler's), the arrays kept as given (float64) and the poses built from them (the gripper's
        ``depth``, m); the uncertainty fields are NaN, point_index is -1."""
        c, b, a, w, s, o = zip(*rows) if rows else ((), (), (), (), (), ())
        as3 = lambda x: np.array(x, dtype=np.float64).reshape(-1, 3)  # noqa: E731
        c, b, a = as3(c), as3(b), as3(a)
        w = np.array(w, dtype=np.float64).reshape(-1)
        t = lambda x: torch.from_numpy(x)  # noqa: E731
        g = len(w)
        nan = np.full(g, np.nan)
        return Grasps(
            poses=contact_grasp_to_pose(t(c), t(b), t(a), t(w), depth).numpy(),
            contacts=c,
            baselines=b,
            approaches=a,
            widths=w,
            scores=np.array(s, dtype=np.float64).reshape(g),
            kappa=nan.copy(),
            log_evidence=nan.copy(),
            posterior_kappa=nan.copy(),
            point_index=np.full(g, -1, dtype=np.int64),
            object_ids=np.array(o, dtype=np.int64).reshape(g),
        )

    def __getitem__(self, idx: Any) -> Grasps:
        """The grasps at ``idx`` (an index array, a boolean mask or a slice), as a new ``Grasps``."""
        if isinstance(idx, (int, np.integer)):
            idx = [int(idx)]
        return Grasps(**{f.name: getattr(self, f.name)[idx] for f in fields(self)})

    def order(self, by: str = "score") -> np.ndarray:
        """Indices best first: by ``score`` (descending), by ``certainty`` (the highest total
        :attr:`certainty`, i.e. the lowest total uncertainty, first) or by ``expected``
        (:attr:`expected_success`). Ties keep the input order. See :func:`ranking`."""
        by = ranking(by)
        key = {"score": self.scores, "certainty": self.certainty, "expected": self.expected_success}[by]
        return np.argsort(-key, kind="stable")

    @property
    def expected_success(self) -> np.ndarray:
        """``score x P(baseline error < 15 deg)`` ``(G,)``: the score discounted by the chance that the
        direction is off by more than a grasp tolerates, under a vMF with the total :attr:`certainty` as
        concentration (``P(angle < t) = (1 - exp(-k (1 - cos t))) / (1 - exp(-2 k))`` on S²). Without any
        concentration (NaN) the score alone."""
        k = np.asarray(self.certainty, np.float64)
        c = 1.0 - np.cos(np.deg2rad(EXPECTED_TOLERANCE_DEG))
        with np.errstate(over="ignore", invalid="ignore"):
            p = -np.expm1(-k * c) / -np.expm1(-2.0 * k)
        return self.scores * np.where(np.isfinite(k) & (k > 0), p, 1.0)

    def ranked(self, by: str = "score") -> Grasps:
        """These grasps sorted best first (see :meth:`order`)."""
        return self[self.order(by)]

    def threshold(
        self,
        min_score: float | None = None,
        min_certainty: float | None = None,
        min_log_evidence: float | None = None,
    ) -> Grasps:
        """The grasps with score >= ``min_score``, certainty >= ``min_certainty`` and log m >=
        ``min_log_evidence`` (each test skipped when None; a NaN evidence fails its test)."""
        keep = np.ones(len(self), dtype=bool)
        if min_score is not None:
            keep &= self.scores >= min_score
        if min_certainty is not None:
            keep &= self.certainty >= min_certainty
        if min_log_evidence is not None:
            keep &= self.log_evidence >= min_log_evidence
        return self[keep]

    def is_most_certain(self, fraction: float) -> np.ndarray:
        """``(G,)`` bool: the grasps at least as certain (total :attr:`certainty`) as the
        ``ceil(fraction G)``-th most certain of these, i.e. the more certain ``fraction`` of them (ties all
        kept; 0.5: at least the median). ``fraction`` in (0, 1]; a NaN certainty (a model without a flow) is
        a ValueError."""
        check_fraction(fraction)
        c = np.asarray(self.certainty, dtype=np.float64)
        if len(c) == 0:
            return np.zeros(0, dtype=bool)
        if not np.isfinite(c).all():
            raise ValueError("ranking by certainty needs finite certainties (a model with a flow)")
        kth = np.sort(c)[::-1][int(np.ceil(fraction * len(c))) - 1]
        return c >= kth

    def most_certain(self, fraction: float) -> Grasps:
        """The more certain ``fraction`` of these grasps, in their order (see :meth:`is_most_certain`)."""
        return self[self.is_most_certain(fraction)]

    def select(
        self, k: int = 10, by: str = "score", generator: np.random.Generator | int | None = None
    ) -> Grasps:
        """One grasp drawn uniformly among the ``k`` best by ``by`` (the paper's rule against stagnation).

        Returns a ``Grasps`` of length 1 (length 0 when there is none). ``generator``: a NumPy generator or
        seed.
        """
        if k < 1:
            raise ValueError(f"k must be >= 1, got {k}")
        if len(self) == 0:
            return self[np.zeros(0, dtype=np.int64)]
        rng = generator if isinstance(generator, np.random.Generator) else np.random.default_rng(generator)
        best = self.order(by)[:k]
        return self[best[int(rng.integers(len(best)))]]

    def save(self, path: str | os.PathLike) -> Path:
        """Write every field to an ``.npz`` file atomically; :meth:`load` reads it back."""
        path = Path(path)
        if path.suffix != ".npz":
            raise ValueError(f"grasps are saved as .npz, got {path}")
        with atomic_open(path) as f:
            np.savez(f, **{f.name: getattr(self, f.name) for f in fields(self)})
        return path

    @staticmethod
    def load(path: str | os.PathLike) -> Grasps:
        """Read a file written by :meth:`save`."""
        with np.load(path) as z:
            missing = (
                {f.name for f in fields(Grasps)} - set(z.files) - {"object_ids"}
            )  # optional (older files)
            if missing:
                raise ValueError(f"{path} is not a grasps file: missing {sorted(missing)}")
            got = {f.name: z[f.name] for f in fields(Grasps) if f.name in z.files}
            got.setdefault("object_ids", _ids(None, len(got["scores"])))
            return Grasps(**got)


_FAR = 1e6  # metres: where padded ground-truth entries are parked so that no query matches them


@dataclass
class GraspTargets:
    """Per predicted contact: matched ``(B, M)`` bool; gt_index ``(B, M)`` into the padded ground truth
    (0 where unmatched); baseline/approach ``(B, M, 3)`` unit; width ``(B, M)`` metres; distance ``(B, M)``
    m."""

    matched: Tensor
    gt_index: Tensor
    baseline: Tensor
    approach: Tensor
    width: Tensor
    distance: Tensor


def match_grasps(
    contacts: Tensor,
    gt_contacts: Tensor,
    gt_baselines: Tensor,
    gt_approaches: Tensor,
    gt_widths: Tensor,
    gt_mask: Tensor,
    radius: float = 0.01,
    inward: Tensor | None = None,
    max_angle_deg: float | None = None,
    candidates: int = 32,
) -> GraspTargets:
    """Each predicted contact takes its nearest ground-truth contact within ``radius`` that is consistent.

    contacts ``(B, M, 3)``; gt_* ``(B, G, ...)`` padded, with gt_mask ``(B, G)`` True for real grasps
    (each stored contact of a pair is its own entry, baseline pointing away from it). Consistent: with
    ``inward (B, M, 3)`` (unit, the negated surface normal at each contact) and ``max_angle_deg``, only
    ground-truth baselines within that angle of the contact's inward normal count, so a contact is not
    given the grasp of another face of the object (a ground-truth baseline lies within the friction cone
    of its own contact's inward normal). Among the ``candidates`` nearest ground-truth entries the first
    consistent one is taken. Contacts with none are unmatched (negatives for the grasp score).

    The paper matches within 2 cm without a consistency test; ``benchmarks/label_ceiling.py`` measures
    what executing these targets achieves for each option (the ceiling of a perfect learner).
    """
    b, m = contacts.shape[:2]
    if gt_contacts.shape[1] == 0:
        z = contacts.new_zeros(b, m)
        return GraspTargets(
            z.bool(), z.long(), contacts.new_zeros(b, m, 3), contacts.new_zeros(b, m, 3), z, z + _FAR
        )
    d2, idx, _, ok = consistent_candidates(  # without the angle gate the nearest entry is the only candidate
        contacts, gt_contacts, gt_baselines, gt_mask, radius, inward, max_angle_deg,
        1 if max_angle_deg is None else candidates,
    )  # fmt: skip
    k = idx.shape[-1]
    first = torch.where(ok, torch.arange(k, device=ok.device), k).min(-1).values  # k where none is ok
    matched = first < k
    pick = first.clamp_max(k - 1).unsqueeze(-1)
    d2 = torch.gather(d2, 2, pick).squeeze(-1)
    idx = torch.where(
        matched, torch.gather(idx, 2, pick).squeeze(-1), torch.zeros_like(matched, dtype=idx.dtype)
    )

    def take(x: Tensor) -> Tensor:
        return torch.gather(x, 1, idx.view(b, m, *([1] * (x.ndim - 2))).expand(b, m, *x.shape[2:]))

    return GraspTargets(matched, idx, take(gt_baselines), take(gt_approaches), take(gt_widths), d2.sqrt())


def consistent_candidates(
    contacts: Tensor,
    gt_contacts: Tensor,
    gt_baselines: Tensor,
    gt_mask: Tensor,
    radius: float,
    inward: Tensor | None = None,
    max_angle_deg: float | None = None,
    candidates: int = 32,
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """The ``candidates`` nearest ground-truth entries of each contact and which of them :func:`match_grasps`
    would accept (within ``radius`` and, with ``max_angle_deg``, within that angle of ``inward``).

    Shapes as in :func:`match_grasps` (at least one ground-truth column). Returns squared distances
    ``(B, M, k)`` (m^2, nearest first), their indices ``(B, M, k)``, their baselines ``(B, M, k, 3)`` and the
    bool mask ``(B, M, k)``; ``k = min(candidates, G)``.
    """
    b, m = contacts.shape[:2]
    parked = torch.where(gt_mask[..., None], gt_contacts, torch.full_like(gt_contacts, _FAR))
    k = min(candidates, gt_contacts.shape[1])
    d2, idx = knn(parked, contacts, k)  # (B, M, k), nearest first
    nb = torch.gather(gt_baselines, 1, idx.reshape(b, m * k, 1).expand(-1, -1, 3)).reshape(b, m, k, 3)
    ok = d2 <= radius**2
    if max_angle_deg is not None:
        if inward is None:
            raise ValueError("max_angle_deg needs the contacts' inward normals (inward=)")
        ok &= (nb * inward.unsqueeze(2)).sum(-1) >= math.cos(math.radians(max_angle_deg))
    return d2, idx, nb, ok


def match_to_ground_truth(
    grasps: Grasps, gt_contacts: np.ndarray, gt_baselines: np.ndarray, radius: float = 0.02
) -> dict[str, Any]:
    """Nearest ground-truth contact of each grasp (:func:`match_grasps` without a radius): distances (m),
    baseline angles (degrees), summary.

    Returns ``{"distance": (G,), "angle_deg": (G,), "nearest": (G,), "within_radius": fraction of grasps whose
    nearest ground-truth contact is closer than ``radius``, "median_distance", "median_angle_deg"}``.
    """
    if len(gt_contacts) == 0 or len(grasps) == 0:
        return {
            "distance": np.zeros(0),
            "angle_deg": np.zeros(0),
            "nearest": np.zeros(0, dtype=np.int64),
            "within_radius": None,
            "median_distance": None,
            "median_angle_deg": None,
        }
    gt_c = np.asarray(gt_contacts, dtype=np.float64)
    t = lambda x: torch.as_tensor(np.asarray(x, dtype=np.float64))[None]  # noqa: E731
    q = len(gt_c)
    mask = torch.ones(1, q, dtype=torch.bool)
    gb = t(gt_baselines)
    nearest = match_grasps(
        t(grasps.contacts), t(gt_c), gb, gb, t(np.zeros(q)), mask, radius=math.inf
    ).gt_index
    nearest = nearest[0].numpy()
    dist = np.linalg.norm(grasps.contacts - gt_c[nearest], axis=1)
    b = gt_baselines[nearest] / np.linalg.norm(gt_baselines[nearest], axis=1, keepdims=True)
    cos = np.clip(np.einsum("ij,ij->i", b, grasps.baselines), -1.0, 1.0)
    angle = np.degrees(np.arccos(cos))
    return {
        "distance": dist,
        "angle_deg": angle,
        "nearest": nearest,
        "within_radius": float((dist < radius).mean()),
        "median_distance": float(np.median(dist)),
        "median_angle_deg": float(np.median(angle)),
    }


def _ids(object_ids: np.ndarray | None, g: int) -> np.ndarray:
    """Object ids ``(g,)`` int64: the given ones, or -1 (unknown)."""
    return (
        np.full(g, -1, dtype=np.int64) if object_ids is None else np.asarray(object_ids, np.int64).reshape(g)
    )
