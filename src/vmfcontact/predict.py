"""Grasp inference: a trained checkpoint + a point cloud -> ranked 6-DoF grasps with their uncertainty.

    python -m vmfcontact.predict ckpt=PATH input=cloud.ply [out=grasps.npz] [render=grasps.png] [top=20]
        [min_score=0.5] [sort=score|certainty|expected] [device=cpu] [seed=0] [viewpoint=x,y,z]
        [collision_check=true|false] [table_height=fit|<z in m>] [gripper=NAME override_gripper=true]
        [width_offset=0.01] [direction_evidence=flow|combined]

By default grasps whose hand, swept in along the approach, would hit an observed point are dropped
(``collision_check=false`` keeps them), and the table is found by a RANSAC plane fit (``table_height=0.0``
when its height is known); the model sees only points above it, as in training. The gripper (its depth in
the poses, its boxes in the collision test) is the one the checkpoint was trained for; another one
(``gripper=NAME``, ``conf/gripper``) is an error unless ``override_gripper=true``. Every predicted width is
widened by ``width_offset`` (m, default 0.01: the hand centred 5 mm further beyond the contact, see
:data:`WIDTH_OFFSET`; 0: the widths as predicted), and the printed widths are those the poses use. With a
stage density (``python -m vmfcontact.fit_density``) the grasp's direction stays the one the model was
trained to predict (``direction_evidence``, :data:`vmfcontact.nn.model.DIRECTION_EVIDENCE`); its evidence
lowers the certainty.

Python::

    predictor = GraspPredictor.from_checkpoint("outputs/.../checkpoints/last.ckpt")
    grasps = predictor.predict(points)                    # (N, 3) metres; normals estimated when not given
    best = grasps.threshold(min_score=0.5).ranked("certainty")
    chosen = best.select(k=10, generator=np.random.default_rng(0))   # random among the 10 best (paper)
    chosen.poses[0]                                        # (4, 4) gripper-to-world, Contact-GraspNet frame

Frame. The model was trained on clouds in a z-up world frame (the table's; approach bins are built from
world +z), so give points in such a frame; a cloud in camera coordinates can be passed with its
``camera_pose`` (camera to world, 4x4) and the grasps come back in the world frame. Normals must point
towards the camera; when they are not given they are estimated with open3d and oriented towards the
``viewpoint`` (the camera centre: ``camera_pose``'s translation, else the input frame's origin).

Inputs of any size are resampled to the checkpoint's N points (without replacement when there are more,
with replacement when there are fewer, seeded: the same cloud gives the same grasps).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch

from vmfcontact.checkpoint import load_checkpoint
from vmfcontact.cli import (
    check_device,
    check_output_path,
    parse_float,
    parse_floats,
    parse_int,
    parse_key_values,
)
from vmfcontact.geometry.collision import swept_hand_collisions
from vmfcontact.geometry.normals import estimate_normals
from vmfcontact.geometry.support import fit_support_plane, height_above
from vmfcontact.grasp import (
    RANKING_ALIASES,
    RANKINGS,
    Grasps,
    contact_grasp_to_pose,
    match_to_ground_truth,
    ranking,
)
from vmfcontact.gripper import FRANKA, Gripper, check_same_gripper, gripper_from_config, load_gripper

__all__ = [
    "Grasps", "GraspPredictor", "load_cloud", "match_to_ground_truth", "main", "CLOUD_EXTENSIONS",
    "WIDTH_OFFSET",
]  # fmt: skip

CLOUD_EXTENSIONS = (".ply", ".pcd", ".npy", ".npz")
WIDTH_OFFSET = 0.01
"""Metres added to every predicted width by default (``GraspPredictor``, the predict and clear CLIs). The hand
opens fully on its way in, so what collides is the far finger, placed by a width that is too short (the
widths miss the far side the camera does not see); centring the hand 5 mm further beyond the contact was
chosen on clearing piles of objects outside the test sets (0 / 5 / 10 / 15 / 20 mm: 71 / 75 / 81 / 81 / 74%
success, 67 / 74 / 83 / 76 / 63% of the objects cleared). 0: the model's widths as predicted."""


def _as_cloud(x: Any, name: str) -> np.ndarray:
    a = np.asarray(x.detach().cpu() if isinstance(x, torch.Tensor) else x)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name} must be an (N, 3) array, got shape {a.shape}")
    if not np.issubdtype(a.dtype, np.number):
        raise ValueError(f"{name} must be numeric, got dtype {a.dtype}")
    bad = ~np.isfinite(a).all(1)
    if bad.any():
        raise ValueError(
            f"{name} has {int(bad.sum())} non-finite (NaN/inf) row(s), e.g. row "
            f"{int(np.flatnonzero(bad)[0])}; "
            "drop them first (invalid depth pixels)"
        )
    return a.astype(np.float64)


class GraspPredictor:
    """A trained vMF-Contact model behind a numpy interface: ``predict(points (N, 3)) -> Grasps``.

    Args:
        model: a ``VmfContact`` (put in eval mode here). num_points: the N the model was trained with.
        device: torch device. normal_knn: neighbours for normal estimation. min_points: smallest cloud
            accepted.
        min_height: metres; the model sees only points higher than this above the support plane (the table),
            as in training (``data.min_height``); None: every point.
        clearance: metres the hand travels along the approach before the grasp (the swept collision test).
        approach_candidates: with the collision test, each contact tries its best-scoring approach bins in
            turn (this many) and keeps the first whose swept hand is free.
        collision_margin: metres the hand's boxes are grown by in the collision test (default 4 mm, the
            labels' margin): what the camera does not see, e.g. an object's far side behind the second finger,
            is not in the cloud. In clearing, 3 mm / 6 mm gave 86% / 94% success at 84% / 68% clearing
            (everyday piles).
        gripper: the hand (its depth places the poses, its boxes the collision test); from a checkpoint:
            the one it was trained for.
        pregrasp_clearance: the hand's opening in the collision test
            (:meth:`vmfcontact.gripper.Gripper.pregrasp_opening`): the grasp's width plus this (m; the
            training labels' check), or the full opening (None). The clearing protocol opens the hand fully;
            checking it so anyway cost success there (85.9% vs 94.1% on everyday piles: fewer grasps pass a
            full-width check of a noisy cloud, and what passes is worse).
        width_offset: metres added to every predicted width (capped at the hand's opening) before the pose
            is placed (:data:`WIDTH_OFFSET`, 1 cm): the hand is centred half of it further along the baseline,
            beyond the contact, and checked for the wider grasp. ``Grasps.widths`` are these widths, the ones
            the poses are placed with. 0: the model's widths.
        direction_evidence: ``"flow"`` or ``"combined"``
            (:data:`vmfcontact.nn.model.DIRECTION_EVIDENCE`): whether a stage density's evidence moves the
            executed direction too, or only the certainty (``VmfContact.set_direction_evidence``).
    """

    def __init__(
        self,
        model: torch.nn.Module,
        num_points: int,
        device: str | torch.device = "cpu",
        normal_knn: int = 30,
        min_points: int = 64,
        min_height: float | None = None,
        clearance: float = 0.05,
        approach_candidates: int = 3,
        collision_margin: float = 0.004,
        gripper: Gripper = FRANKA,
        pregrasp_clearance: float | None = 0.02,
        width_offset: float = WIDTH_OFFSET,
        direction_evidence: str = "flow",
    ) -> None:
        self.device = torch.device(device)
        self.model = model.to(self.device).eval()
        self.num_points, self.normal_knn, self.min_points = int(num_points), int(normal_knn), int(min_points)
        self.min_height = None if min_height is None else float(min_height)
        self.clearance, self.approach_candidates = float(clearance), int(approach_candidates)
        self.collision_margin = float(collision_margin)
        self.gripper = gripper
        gripper.pregrasp_opening(0.0, pregrasp_clearance)  # a bad value fails here, not at the first grasp
        self.pregrasp_clearance = pregrasp_clearance
        if not (np.isfinite(width_offset) and 0.0 <= width_offset < gripper.max_width):
            raise ValueError(f"width_offset must be in [0, {gripper.max_width}) m, got {width_offset!r}")
        self.width_offset = float(width_offset)
        self.model.set_direction_evidence(direction_evidence)
        self.config: dict[str, Any] = {}

    @classmethod
    def from_checkpoint(
        cls,
        path: str | os.PathLike,
        device: str | torch.device = "cpu",
        gripper: Gripper | None = None,
        override_gripper: bool = False,
        **kwargs: Any,
    ) -> GraspPredictor:
        """Load a checkpoint written by ``train.py``; errors name the file and the problem.

        gripper: None (the one the checkpoint was trained for; Franka for checkpoints from before grippers
        were configurable), or a gripper, which must be that one unless ``override_gripper``
        (:class:`vmfcontact.gripper.GripperError` naming both)."""
        model, _, cfg, step = load_checkpoint(path)
        trained = gripper_from_config(cfg.get("gripper"), f"checkpoint {path}: gripper")
        if gripper is not None:
            check_same_gripper(trained, gripper, f"checkpoint {path}", override_gripper)
        kwargs.setdefault("min_height", cfg["data"].get("min_height"))
        kwargs["gripper"] = gripper or trained
        pred = cls(model, num_points=int(cfg["data"]["num_points"]), device=device, **kwargs)
        pred.config, pred.step = cfg, step
        return pred

    @property
    def direction_evidence(self) -> str:
        """The model's (``VmfContact.set_direction_evidence``): whose evidence places the directions."""
        return self.model.direction_evidence

    @property
    def has_flow(self) -> bool:
        return getattr(self.model, "flow", None) is not None

    @torch.no_grad()
    def predict(
        self,
        points: Any,
        normals: Any = None,
        camera_pose: Any = None,
        viewpoint: Any = None,
        seed: int = 0,
        table_height: float | None = None,
        collision_check: bool = False,
    ) -> Grasps:
        """Grasps for one cloud.

        points ``(P, 3)`` m; normals ``(P, 3)`` towards the camera, or None (estimated); camera_pose
        ``(4, 4)`` camera to world when the points are in camera coordinates (normals rotate with them);
        viewpoint ``(3,)`` the camera centre for orienting estimated normals; seed: the resampling to N
        points.
        table_height: the support plane's z (m) when known; None: fitted (RANSAC, ``geometry.support``).
        collision_check: drop grasps whose hand, opened to the pre-grasp width and swept in along the
        approach by ``clearance``, hits an observed point (``geometry.collision``); each contact first tries
        its ``approach_candidates`` best approach bins.
        Returns one grasp per contact candidate (N', fewer with the collision check), in the world frame.
        """
        pts = _as_cloud(points, "points")
        if len(pts) < self.min_points:
            raise ValueError(
                f"the cloud has {len(pts)} points; at least {self.min_points} are needed "
                f"(the model samples {self.num_points})"
            )
        if normals is not None:
            nrm = _as_cloud(normals, "normals")
            if nrm.shape != pts.shape:
                raise ValueError(f"normals {nrm.shape} and points {pts.shape} differ in shape")
            length = np.linalg.norm(nrm, axis=1, keepdims=True)
            if (length < 1e-8).any():
                raise ValueError(f"normals has {int((length < 1e-8).sum())} zero-length row(s)")
            nrm = nrm / length
        if camera_pose is not None:
            T = np.asarray(camera_pose, dtype=np.float64)
            if T.shape != (4, 4) or not np.isfinite(T).all():
                raise ValueError(f"camera_pose must be a finite (4, 4) matrix, got shape {T.shape}")
            eye = T[:3, 3] if viewpoint is None else np.asarray(viewpoint, dtype=np.float64)
            pts = pts @ T[:3, :3].T + T[:3, 3]
            nrm = None if normals is None else nrm @ T[:3, :3].T
        else:
            eye = np.zeros(3) if viewpoint is None else np.asarray(viewpoint, dtype=np.float64)

        rng = np.random.default_rng(seed)
        pool = self._above_table(pts, table_height, seed)
        pick = pool[rng.choice(len(pool), self.num_points, replace=len(pool) < self.num_points)]
        center = pts[pick].mean(0)
        xyz = torch.as_tensor(pts[pick] - center, dtype=torch.float32, device=self.device)[None]
        if normals is None:  # estimated at the contact candidates only (the model uses no other normal)
            knn = min(self.normal_knn, len(pts))

            def n(index: torch.Tensor) -> torch.Tensor:
                at = pick[index[0].cpu().numpy()]
                return torch.as_tensor(
                    estimate_normals(pts, eye, knn, at=at), dtype=torch.float32, device=self.device
                )[None]
        else:
            n = torch.as_tensor(nrm[pick], dtype=torch.float32, device=self.device)[None]
        out = self.model(xyz, n, use_folding=False)
        grasps = self._to_grasps(out, center, pick)
        return self._collision_free(grasps, out, pts) if collision_check else grasps

    def _above_table(self, pts: np.ndarray, table_height: float | None, seed: int) -> np.ndarray:
        """Indices of the points the model samples from: those above the support plane by ``min_height``."""
        every = np.arange(len(pts))
        if self.min_height is None:
            return every
        if table_height is not None:
            height = pts[:, 2] - float(table_height)
        else:
            plane = fit_support_plane(pts, seed=seed)
            if plane is None:  # no table in view
                return every
            height = height_above(pts, plane)
        above = np.flatnonzero(height > self.min_height)
        return above if len(above) >= self.min_points else every

    def _collision_free(self, grasps: Grasps, out: Any, cloud: np.ndarray) -> Grasps:
        """For each contact, the first of its best approach bins whose swept hand is free of the cloud."""
        k = max(1, min(self.approach_candidates, out.approach_scores.shape[-1]))
        order = out.approach_scores[0].argsort(-1, descending=True)[:, :k]  # (G, k)
        bins = torch.gather(out.approach_bins[0], 1, order[..., None].expand(-1, -1, 3))  # (G, k, 3)
        g = len(grasps)
        c = torch.as_tensor(grasps.contacts, dtype=torch.float64)[:, None].expand(g, k, 3)
        b = torch.as_tensor(grasps.baselines, dtype=torch.float64)[:, None].expand(g, k, 3)
        w = torch.as_tensor(grasps.widths, dtype=torch.float64)[:, None].expand(g, k)
        poses = contact_grasp_to_pose(c, b, bins.double().cpu(), w, self.gripper.depth)  # (G, k, 4, 4)
        opening = self.gripper.pregrasp_opening(grasps.widths, self.pregrasp_clearance)
        hit = swept_hand_collisions(
            cloud,
            poses.reshape(-1, 4, 4).numpy(),
            np.repeat(opening, k),
            clearance=self.clearance,
            margin=self.collision_margin,
            hand=self.gripper,
        ).reshape(g, k)
        free = ~hit
        first = np.where(free.any(1), free.argmax(1), -1)
        keep = np.flatnonzero(first >= 0)
        chosen = poses.numpy()[keep, first[keep]]
        out_g = grasps[keep]
        out_g.poses = chosen
        out_g.approaches = chosen[:, :3, 2].copy()
        return out_g

    def _to_grasps(self, out: Any, center: np.ndarray, pick: np.ndarray) -> Grasps:
        c = torch.as_tensor(center, dtype=out.contacts.dtype, device=out.contacts.device)
        contacts = out.contacts[0] + c
        baseline, approach, width = out.direction[0], out.approach[0], out.width[0]
        if self.width_offset:
            width = (width + self.width_offset).clamp(max=self.gripper.max_width)
        poses = contact_grasp_to_pose(contacts, baseline, approach, width, self.gripper.depth)
        nan = torch.full_like(width, float("nan"))
        as_np = lambda t: t.detach().cpu().double().numpy()  # noqa: E731
        return Grasps(
            poses=as_np(poses),
            contacts=as_np(contacts),
            baselines=as_np(torch.nn.functional.normalize(baseline, dim=-1)),
            approaches=as_np(poses[:, :3, 2]),
            widths=as_np(width),
            scores=as_np(out.score[0]),
            kappa=as_np(out.kappa[0]),
            log_evidence=as_np(out.log_evidence[0] if out.log_evidence is not None else nan),
            posterior_kappa=as_np(out.posterior_kappa[0] if out.posterior_kappa is not None else nan),
            point_index=pick[out.index[0].cpu().numpy()],
            object_ids=np.full(out.index.shape[1], -1, dtype=np.int64),
        )


def load_cloud(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray | None, Any]:
    """Read a cloud: ``(points (P, 3), normals (P, 3) or None, scene or None)``.

    .ply / .pcd (open3d; normals when the file has them); .npy ``(P, 3)`` or ``(P, 6)`` (xyz, normal);
    .npz: a vmfcontact scene file (its view, normals and ground-truth grasps) or any archive with a
    ``points`` array (and optionally ``normals``). Errors name the file and the problem.
    """
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in CLOUD_EXTENSIONS:
        raise ValueError(
            f"{path}: unknown point-cloud extension {ext!r}; supported: {', '.join(CLOUD_EXTENSIONS)}"
        )
    if not path.is_file():
        raise FileNotFoundError(f"point-cloud file {path} does not exist")
    if ext in (".ply", ".pcd"):
        import open3d as o3d

        from vmfcontact.cloud_io import check_cloud_file

        announced = check_cloud_file(path)  # open3d pads a truncated file with zeros
        pc = o3d.io.read_point_cloud(str(path), format="auto", print_progress=False)
        pts = np.asarray(pc.points)
        if len(pts) == 0:
            raise ValueError(f"{path}: no points read (empty or not a valid {ext} file)")
        if len(pts) != announced:
            raise ValueError(f"{path}: the header announces {announced} points, {len(pts)} were read")
        if not np.isfinite(pts).all():
            raise ValueError(
                f"{path}: {int((~np.isfinite(pts)).any(1).sum())} point(s) with NaN or infinite coordinates"
            )
        return pts, (np.asarray(pc.normals) if pc.has_normals() else None), None
    try:
        if ext == ".npy":
            a = np.load(path, allow_pickle=False)
            if a.ndim != 2 or a.shape[1] not in (3, 6):
                raise ValueError(f"{path}: expected an (N, 3) or (N, 6) array, got shape {a.shape}")
            return a[:, :3], (a[:, 3:] if a.shape[1] == 6 else None), None
        with np.load(path, allow_pickle=False) as z:
            keys = set(z.files)
            if {"points", "grasp_contacts", "meta"} <= keys:
                from vmfcontact.data.scene import load_scene

                scene = load_scene(path)
                return scene.points, scene.normals, scene
            if "points" not in keys:
                raise ValueError(f"{path}: an .npz input needs a 'points' array (found {sorted(keys)})")
            return z["points"], (z["normals"] if "normals" in keys else None), None
    except ValueError:
        raise
    except Exception as e:  # truncated or foreign files raise many different errors
        raise ValueError(f"{path}: cannot read: {type(e).__name__}: {e}") from e


_ARGS = {
    "ckpt",
    "direction_evidence",
    "input",
    "out",
    "render",
    "top",
    "min_score",
    "sort",
    "device",
    "seed",
    "viewpoint",
    "camera_pose",
    "collision_check",
    "table_height",
    "gripper",
    "override_gripper",
    "width_offset",
}


def _read_pose(path: str) -> np.ndarray:
    """A camera pose file (.npy, 4x4 camera to world, finite); ``ValueError`` naming the file."""
    try:
        pose = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise FileNotFoundError(f"camera_pose={path}: no such file") from None
    except (OSError, ValueError, EOFError) as e:
        raise ValueError(f"camera_pose={path}: not a .npy array ({type(e).__name__}: {e})") from None
    if not isinstance(pose, np.ndarray) or pose.shape != (4, 4):
        raise ValueError(
            f"camera_pose={path}: expected a 4x4 array, got shape {getattr(pose, 'shape', None)}"
        )
    if not np.isfinite(pose).all():
        raise ValueError(f"camera_pose={path}: the pose has NaN or infinite entries")
    return pose.astype(np.float64)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """CLI (see the module docstring). Prints the top grasps; returns a summary dict."""
    a = parse_key_values(
        sys.argv[1:] if argv is None else argv,
        _ARGS,
        ("ckpt", "input"),
        "python -m vmfcontact.predict ckpt=PATH input=FILE [out=grasps.npz] [render=grasps.png]",
    )
    try:
        sort = a.get("sort", "score")
        if sort not in RANKINGS and sort not in RANKING_ALIASES:
            raise ValueError(f"sort must be one of {RANKINGS}, got {sort!r}")
        sort = ranking(sort)
        top = parse_int(a.get("top", "20"), "top", 0)
        min_score, seed = (
            parse_float(a.get("min_score", "0"), "min_score"),
            parse_int(a.get("seed", "0"), "seed"),
        )
        width_offset = parse_float(a["width_offset"], "width_offset") if "width_offset" in a else WIDTH_OFFSET
        direction_evidence = a.get("direction_evidence", "flow")
        viewpoint = parse_floats(a["viewpoint"], "viewpoint", 3) if "viewpoint" in a else None
        camera_pose = _read_pose(a["camera_pose"]) if "camera_pose" in a else None
        check = a.get("collision_check", "true").lower()
        if check not in ("true", "false"):
            raise ValueError(f"collision_check must be true or false, got {a['collision_check']!r}")
        table_height = (
            None if a.get("table_height", "fit") == "fit" else parse_float(a["table_height"], "table_height")
        )
        device = check_device(a.get("device", "cpu"))
        if "out" in a:  # outputs are checked before any work: nothing is half-written
            check_output_path(a["out"], "out", (".npz",))
        if "render" in a:
            check_output_path(a["render"], "render", (".png", ".jpg", ".pdf", ".svg"))
        points, normals, scene = load_cloud(a["input"])
        if scene is not None and camera_pose is None and viewpoint is None:
            viewpoint = scene.camera_pose[:3, 3]  # a scene file is in world coordinates; its camera is known
        override = a.get("override_gripper", "false").lower()
        if override not in ("true", "false"):
            raise ValueError(f"override_gripper must be true or false, got {a['override_gripper']!r}")
        predictor = GraspPredictor.from_checkpoint(
            a["ckpt"],
            device=device,
            gripper=load_gripper(a["gripper"]) if "gripper" in a else None,
            override_gripper=override == "true",
            width_offset=width_offset,
            direction_evidence=direction_evidence,
        )
        if scene is not None and "table_height" not in a:
            table_height = 0.0  # a scene file's world frame has its table at z = 0
        grasps = predictor.predict(
            points,
            normals,
            camera_pose=camera_pose,
            viewpoint=viewpoint,
            seed=seed,
            table_height=table_height,
            collision_check=check == "true",
        )
    except (OSError, ValueError) as e:
        raise SystemExit(f"[vmfcontact.predict] error: {e}") from e
    shown = grasps.threshold(min_score=min_score).ranked(sort)[:top]
    print(
        f"[vmfcontact.predict] {len(points)} points -> {len(grasps)} grasps; {len(shown)} best by {sort} "
        f"(score >= {min_score}):"
    )
    print("  rank  score  width_mm  kappa  log_m  kappa_post  contact_m")
    for i in range(min(len(shown), 10)):
        c = shown.contacts[i]
        print(
            f"  {i:4d}  {shown.scores[i]:.3f}  {1000 * shown.widths[i]:8.1f}  {shown.kappa[i]:5.1f}  "
            f"{shown.log_evidence[i]:5.1f}  {shown.posterior_kappa[i]:10.1f}  "
            f"({c[0]:.3f}, {c[1]:.3f}, {c[2]:.3f})"
        )
    summary: dict[str, Any] = {"num_points": len(points), "num_grasps": len(grasps), "shown": len(shown)}
    if scene is not None:
        m = match_to_ground_truth(shown, scene.grasp_contacts, scene.grasp_baselines)
        summary["match"] = {k: v for k, v in m.items() if not isinstance(v, np.ndarray)}
        if m["median_distance"] is None:
            print("  ground truth: the scene has no grasps to compare with")
        else:
            print(
                f"  nearest ground-truth grasp of the {len(shown)} shown: median distance "
                f"{1000 * m['median_distance']:.1f} mm, median baseline error "
                f"{m['median_angle_deg']:.1f} deg, "
                f"{100 * m['within_radius']:.0f}% within 2 cm"
            )
    try:  # the picture first: the grasps file is written only when everything else worked
        if "render" in a:
            from vmfcontact.viz import render_grasps

            gt = (
                None
                if scene is None
                else (scene.grasp_contacts, scene.grasp_baselines, scene.grasp_approaches, scene.grasp_widths)
            )
            world = points if camera_pose is None else points @ camera_pose[:3, :3].T + camera_pose[:3, 3]
            summary["render"] = str(
                render_grasps(
                    world, shown, a["render"], gt=gt, title=Path(a["input"]).name, gripper=predictor.gripper
                )
            )
            print(f"  picture: {summary['render']}")
        if "out" in a:
            summary["out"] = str(grasps.ranked(sort).save(a["out"]))
            print(f"  all grasps (ranked by {sort}): {summary['out']}")
    except (OSError, ValueError) as e:
        raise SystemExit(f"[vmfcontact.predict] error: {e}") from e
    return summary


if __name__ == "__main__":
    main()
