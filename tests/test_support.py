"""Support plane: RANSAC fit against a known table, the depth-scale correction against its closed form, and
the generator's views agreeing with their world-frame ground truth after the correction."""

import numpy as np
import pytest
from conftest import sim_config
from omegaconf import OmegaConf

from vmfcontact import CONF_DIR
from vmfcontact.geometry.support import Plane, correct_depth_scale, fit_support_plane, height_above


def _tabletop(rng, n_table=6000, n_obj=2000, z0=0.0):
    table = np.c_[rng.uniform(-0.3, 0.3, (n_table, 2)), z0 + rng.normal(0, 0.001, n_table)]
    obj = rng.uniform([-0.05, -0.05, z0 + 0.01], [0.05, 0.05, z0 + 0.1], (n_obj, 3))
    return np.concatenate([table, obj])


def test_fit_finds_the_table_and_heights_are_signed_distances():
    rng = np.random.default_rng(0)
    pts = _tabletop(rng, z0=0.02)
    plane = fit_support_plane(pts, seed=1)
    assert plane is not None
    assert plane.normal[2] > 0.999
    assert abs(plane.offset - 0.02) < 1e-3
    h = height_above(pts, plane)
    np.testing.assert_allclose(h, pts @ plane.normal - plane.offset)
    assert (h[6000:] > 0.009).all()
    # the same cloud and seed give the same plane; a wall (no table in view) gives None
    again = fit_support_plane(pts, seed=1)
    np.testing.assert_array_equal(again.normal, plane.normal)
    wall = np.c_[rng.normal(0, 0.001, 3000), rng.uniform(-0.3, 0.3, (3000, 2))]
    assert fit_support_plane(wall) is None


@pytest.mark.parametrize("scale", [0.96, 1.0, 1.035])
def test_depth_scale_correction_recovers_the_true_cloud(scale):
    rng = np.random.default_rng(1)
    true = _tabletop(rng)
    eye = np.array([0.1, -0.2, 0.6])
    observed = eye + scale * (true - eye)  # one depth scale for the whole image: points move along their rays
    plane = fit_support_plane(observed, seed=0)
    fixed, s = correct_depth_scale(observed, eye, plane, true_offset=0.0)
    assert abs(s - scale) < 2e-3
    assert np.median(np.linalg.norm(fixed - true, axis=1)) < 1e-3
    # a fit that implies an absurd scale corrects nothing
    far = Plane(np.array([0.0, 0.0, 1.0]), -0.3)
    same, s = correct_depth_scale(observed, eye, far)
    assert s == 1.0
    assert np.array_equal(same, observed)


def test_generated_views_agree_with_their_ground_truth_after_the_correction():
    """On real generated views (GIGA dex noise), object points lie within a median 2.5 mm of the true surface
    with the correction, and further without it (the noise's depth scale moves them ~1 cm)."""
    from pathlib import Path

    from scipy.spatial import cKDTree

    from vmfcontact.sim.objects import load_object_set
    from vmfcontact.sim.pipeline import GenConfig, generate_scene

    conf = Path(CONF_DIR)
    objs = load_object_set(OmegaConf.to_container(OmegaConf.load(conf / "objects" / "everyday.yaml")))
    errors = {}
    for corr in (True, False):
        cfg = GenConfig.from_dict({**sim_config("default"), "camera": sim_config("small")["camera"]})
        cfg.labels.pairs_per_object, cfg.labels.gt_points, cfg.depth_correction = 1, 8000, corr
        med = []
        for i in range(3):
            d = generate_scene(objs, cfg, seed=5, index=i)[0]
            on = d.point_object_ids >= 0
            med.append(np.median(cKDTree(d.gt_points).query(d.points[on])[0]))
        errors[corr] = float(np.median(med))
    print(
        f"\nmedian object point to surface: corrected {1000 * errors[True]:.1f} mm, raw "
        f"{1000 * errors[False]:.1f} mm"
    )
    assert errors[True] < 2.5e-3
    assert errors[False] > 1.5 * errors[True]
