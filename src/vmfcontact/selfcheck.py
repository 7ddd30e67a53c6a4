"""Self-check of an installed stack: every dependency imports, and each does one real thing.

Run ``python -m vmfcontact.selfcheck``. Prints a table of versions and checks; exits 1 if any fails.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import math
import sys
import time
from collections.abc import Callable

# import name -> distribution name
DEPENDENCIES = {
    "torch": "torch", "lightning": "lightning", "hydra": "hydra-core", "omegaconf": "omegaconf",
    "normflows": "normflows", "torchmetrics": "torchmetrics", "wandb": "wandb", "open3d": "open3d",
    "pybullet": "pybullet", "numpy": "numpy", "scipy": "scipy", "matplotlib": "matplotlib",
}  # fmt: skip


def _vmf_check() -> str:
    import torch
    from scipy import integrate

    from vmfcontact.distributions import vmf

    k = 10.0
    mu = torch.tensor([0.0, 0.6, 0.8], dtype=torch.float64)
    x = vmf.sample(
        mu, torch.tensor(k, dtype=torch.float64), 100_000, generator=torch.Generator().manual_seed(0)
    )
    mean_cos = float((x @ mu).mean())
    a3 = float(vmf.mean_resultant_length(torch.tensor(k, dtype=torch.float64)))
    integral = 2 * math.pi * integrate.quad(lambda t: math.exp(k * t), -1, 1)[0]
    log_c3 = float(vmf.log_normalizer(torch.tensor(k, dtype=torch.float64)))
    assert abs(mean_cos - a3) < 5e-3, (mean_cos, a3)
    assert abs(log_c3 + math.log(integral)) < 1e-10, (log_c3, integral)
    return f"E[mu.x] {mean_cos:.4f} vs A3(10) {a3:.4f}; log C3(10) {log_c3:.6f} = -log(quad)"


def _flow_check() -> str:
    import normflows as nf
    import torch

    d = 4
    flows = [nf.flows.Residual(nf.nets.LipschitzMLP([d, 16, d], init_zeros=True), reduce_memory=True)]
    model = nf.NormalizingFlow(nf.distributions.GaussianMixture(3, d, trainable=True), flows).float()
    lp = model.log_prob(torch.randn(8, d))
    assert lp.shape == (8,) and torch.isfinite(lp).all()
    return "normflows residual flow on a GMM base: finite log_prob"


def _pybullet_check() -> str:
    import pybullet as p
    import pybullet_data

    cid = p.connect(p.DIRECT)
    try:
        p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=cid)
        p.setGravity(0, 0, -9.81, physicsClientId=cid)
        p.loadURDF("plane.urdf", physicsClientId=cid)
        body = p.loadURDF("cube_small.urdf", [0, 0, 0.2], physicsClientId=cid)
        for _ in range(480):
            p.stepSimulation(physicsClientId=cid)
        z = p.getBasePositionAndOrientation(body, physicsClientId=cid)[0][2]
    finally:
        p.disconnect(cid)
    assert abs(z - 0.025) < 5e-3, z  # cube_small is 5 cm: it rests on the plane
    return f"cube dropped from 0.2 m rests at z = {z:.4f} m"


def _open3d_check() -> str:
    import numpy as np
    import open3d as o3d

    rng = np.random.default_rng(0)
    pts = np.c_[rng.uniform(-1, 1, (500, 2)), np.zeros(500)]
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(20))
    nz = np.abs(np.asarray(pcd.normals)[:, 2])
    assert nz.min() > 0.99, nz.min()
    return "normals of a plane are +-z"


CHECKS: dict[str, Callable[[], str]] = {
    "vmf math": _vmf_check,
    "normflows": _flow_check,
    "pybullet": _pybullet_check,
    "open3d": _open3d_check,
}


def main() -> int:
    failed = 0
    print(f"python {sys.version.split()[0]}")
    for name, dist in DEPENDENCIES.items():
        try:
            importlib.import_module(name)
            print(f"  {dist:<13} {importlib.metadata.version(dist)}")
        except Exception as exc:  # report every broken import, not just the first
            failed += 1
            print(f"  {name:<13} FAILED: {type(exc).__name__}: {exc}")
    for name, check in CHECKS.items():
        t0 = time.perf_counter()
        try:
            msg = check()
            print(f"  [ok]   {name:<10} {msg} ({time.perf_counter() - t0:.2f} s)")
        except Exception as exc:
            failed += 1
            print(f"  [FAIL] {name:<10} {type(exc).__name__}: {exc}")
    print("self-check passed" if not failed else f"self-check: {failed} failure(s)")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
