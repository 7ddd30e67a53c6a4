"""Cameras: poses on a spherical cap, intrinsics, headless depth rendering, depth noise, back-projection.

Conventions: ``camera_pose (4,4)`` maps camera to world, camera axes as in OpenCV (x right, y down,
z forward); ``intrinsics (3,3)`` the pinhole matrix K in pixels with the principal point at pixel
centres' coordinates (pixel (u, v) has its centre at (u, v)). Depth is planar z-depth in metres.
"""

from __future__ import annotations

import contextlib
import os
import pkgutil
import sys
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import zoom

from .bullet import p


@dataclass
class CameraConfig:
    """Camera options. Cap: distance ``radius`` (m) from ``target``, polar angle from vertical (rad)."""

    width: int = 640
    height: int = 480
    fx: float = 540.0
    fy: float = 540.0
    cx: float | None = None  # principal point (pixels); None: width / 2
    cy: float | None = None
    near: float = 0.1
    far: float = 2.0
    radius_min: float = 0.48  # VGN: 1.6..2.4 x workspace size
    radius_max: float = 0.72
    polar_min: float = 0.0
    polar_max: float = float(np.pi / 4)
    target: tuple[float, float, float] = (0.15, 0.15, 0.0)
    renderer: str = "auto"  # "auto" (EGL where it loads, else TinyRenderer), "egl", "tiny"
    noise: str = "dex"  # "dex" (GIGA) or "none"

    def __post_init__(self) -> None:
        if self.renderer not in ("auto", "egl", "tiny"):
            raise ValueError(f"camera.renderer must be auto, egl or tiny, got {self.renderer!r}")
        if self.noise not in ("dex", "none"):
            raise ValueError(f"camera.noise must be 'dex' or 'none', got {self.noise!r}")
        for key in ("width", "height"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"sim.camera.{key} must be a positive integer (pixels), got {v!r}")
        for key in ("fx", "fy", "near", "far"):
            if not (isinstance(getattr(self, key), (int, float)) and getattr(self, key) > 0):
                raise ValueError(f"sim.camera.{key} must be > 0, got {getattr(self, key)!r}")
        if self.near >= self.far:
            raise ValueError(f"sim.camera.near ({self.near}) must be below sim.camera.far ({self.far})")


def intrinsics(cfg: CameraConfig) -> np.ndarray:
    """Pinhole matrix ``(3,3)``; the principal point defaults to the image centre (W/2, H/2)."""
    cx = cfg.width / 2 if cfg.cx is None else cfg.cx
    cy = cfg.height / 2 if cfg.cy is None else cfg.cy
    return np.array([[cfg.fx, 0, cx], [0, cfg.fy, cy], [0, 0, 1]], dtype=np.float64)


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Camera-to-world ``(4,4)`` (OpenCV axes) at ``eye`` looking at ``target``, world z up in the image."""
    z = target - eye
    z = z / np.linalg.norm(z)
    up = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.999 else np.array([0.0, 1.0, 0.0])
    x = np.cross(z, up)  # right
    x /= np.linalg.norm(x)
    y = np.cross(z, x)  # down
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


def sample_pose(cfg: CameraConfig, rng: np.random.Generator) -> np.ndarray:
    """A random camera-to-world pose ``(4,4)`` on the spherical cap around ``cfg.target``."""
    r = rng.uniform(cfg.radius_min, cfg.radius_max)
    theta = rng.uniform(cfg.polar_min, cfg.polar_max)
    phi = rng.uniform(0, 2 * np.pi)
    t = np.asarray(cfg.target, dtype=np.float64)
    eye = t + r * np.array([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)])
    return look_at(eye, t)


# Where each renderer samples a pixel, in pixels, relative to the OpenCV pixel coordinate: EGL follows
# OpenGL (centre at +0.5, +0.5); TinyRenderer samples half a pixel off in x and y (measured here by
# fitting rendered spheres: with these offsets both put them within 0.1 pixel of the truth).
_PIXEL_OFFSET = {True: (0.5, 0.5), False: (0.0, 1.0)}


def gl_matrices(
    pose: np.ndarray, K: np.ndarray, cfg: CameraConfig, egl: bool = True
) -> tuple[list[float], list[float]]:
    """pybullet view and projection matrices (column-major lists) for an OpenCV pose and intrinsics.

    Built directly from K, so an off-centre principal point is honoured (computeProjectionMatrixFOV
    cannot do that); ``egl`` picks the renderer's pixel-centre convention.
    """
    W, H, n, f = cfg.width, cfg.height, cfg.near, cfg.far
    ox, oy = _PIXEL_OFFSET[bool(egl)]
    world_to_gl = np.diag([1.0, -1.0, -1.0, 1.0]) @ np.linalg.inv(pose)
    proj = np.array(
        [
            [2 * K[0, 0] / W, 0, 1 - 2 * (K[0, 2] + ox) / W, 0],
            [0, 2 * K[1, 1] / H, 2 * (K[1, 2] + oy) / H - 1, 0],
            [0, 0, -(f + n) / (f - n), -2 * f * n / (f - n)],
            [0, 0, -1, 0],
        ]
    )
    return world_to_gl.T.reshape(-1).tolist(), proj.T.reshape(-1).tolist()


@contextlib.contextmanager
def quiet_stdout():
    """Silence C-level stdout and stderr (the EGL plugin prints GL vendor strings on load and unload)."""
    try:
        sys.stdout.flush()
        sys.stderr.flush()
        saved = [os.dup(1), os.dup(2)]
    except (OSError, ValueError):  # no real fds (e.g. captured): nothing to silence
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        for fd, s in zip((1, 2), saved):
            os.dup2(s, fd)
            os.close(s)
        os.close(devnull)


def load_egl(cid: int) -> bool:
    """Try to load pybullet's EGL renderer plugin into a client; True when it loaded.

    Load it before creating bodies: it only draws bodies created after it.
    """
    loader = pkgutil.get_loader("eglRenderer")
    if loader is None:
        return False
    try:
        with quiet_stdout():
            return p.loadPlugin(loader.get_filename(), "_eglRendererPlugin", physicsClientId=cid) >= 0
    except Exception:  # any failure means "no EGL"
        return False


def render_rgb(cid: int, pose: np.ndarray, cfg: CameraConfig, egl: bool) -> np.ndarray:
    """An RGB picture ``(H, W, 3)`` uint8 from the camera at ``pose`` (camera to world, OpenCV axes) with
    ``cfg``'s size and intrinsics (for figures; :func:`render` gives the depth the data is made of)."""
    view, proj = gl_matrices(pose, intrinsics(cfg), cfg, egl)
    renderer = p.ER_BULLET_HARDWARE_OPENGL if egl else p.ER_TINY_RENDERER
    rgba = p.getCameraImage(cfg.width, cfg.height, view, proj, renderer=renderer, physicsClientId=cid)[2]
    return np.asarray(rgba, dtype=np.uint8).reshape(cfg.height, cfg.width, 4)[..., :3]


def render(
    cid: int, pose: np.ndarray, K: np.ndarray, cfg: CameraConfig, egl: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Render depth ``(H,W)`` float32 metres (``far`` / inf-free: background = ``far``) and the
    segmentation ``(H,W)`` int32 of pybullet body ids (-1 background)."""
    view, proj = gl_matrices(pose, K, cfg, egl)
    renderer = p.ER_BULLET_HARDWARE_OPENGL if egl else p.ER_TINY_RENDERER
    with quiet_stdout() if egl else contextlib.nullcontext():  # EGL prints on its first frame
        _, _, _, zbuf, seg = p.getCameraImage(
            cfg.width, cfg.height, view, proj, renderer=renderer, physicsClientId=cid
        )
    z = np.asarray(zbuf, dtype=np.float64).reshape(cfg.height, cfg.width)
    n, f = cfg.near, cfg.far
    depth = f * n / (f - (f - n) * z)
    seg = np.asarray(seg, dtype=np.int64).reshape(cfg.height, cfg.width)
    seg = np.where(seg >= 0, seg & ((1 << 24) - 1), -1)
    return depth.astype(np.float32), seg.astype(np.int32)


def dex_noise(
    depth: np.ndarray,
    rng: np.random.Generator,
    gamma_shape: float = 1000.0,
    gamma_scale: float = 0.001,
    sigma: float = 0.005,
    prob: float = 0.5,
    downscale: int = 4,
) -> np.ndarray:
    """GIGA's "dex" depth noise: scale the whole image by one Gamma(k, theta) draw (~3% std) and, with
    probability ``prob``, add a smooth Gaussian field (std ``sigma`` m, drawn on a 1/``downscale`` grid
    and upsampled bicubically). ``depth (H,W)`` m in, same shape out."""
    out = depth.astype(np.float64) * rng.gamma(gamma_shape, gamma_scale)
    if rng.random() < prob:
        H, W = depth.shape
        h, w = max(H // downscale, 2), max(W // downscale, 2)
        field = zoom(rng.normal(0.0, sigma, (h, w)), (H / h, W / w), order=3)[:H, :W]
        out += field
    return out.astype(np.float32)


def back_project(depth: np.ndarray, K: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """World points ``(H*W,3)`` m of every pixel (row-major), from depth ``(H,W)``, K and camera-to-world."""
    H, W = depth.shape
    v, u = np.mgrid[0:H, 0:W]
    z = depth.reshape(-1).astype(np.float64)
    x = (u.reshape(-1) - K[0, 2]) / K[0, 0] * z
    y = (v.reshape(-1) - K[1, 2]) / K[1, 1] * z
    cam = np.stack([x, y, z], 1)
    return cam @ pose[:3, :3].T + pose[:3, 3]
