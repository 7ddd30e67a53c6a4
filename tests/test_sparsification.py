"""Sparsification: hand-computed cases, a plain NumPy reference, pooling across instances and ranks."""

import os

import numpy as np
import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from vmfcontact.metrics import (
    Sparsification,
    angular_error_deg,
    gap_interval,
    max_mean_angle_deg,
    plot_sparsification,
    sparsification,
)


def numpy_reference(error, uncertainty, fractions):
    """Independent reference: for each fraction, enumerate tie-groups of uncertainty explicitly."""
    e, u = np.asarray(error, float), np.asarray(uncertainty, float)
    n = len(e)
    order = np.argsort(u, kind="stable")
    e_s, u_s = e[order], u[order]
    vals = e_s.copy()
    for val in np.unique(u_s):
        idx = np.where(u_s == val)[0]
        vals[idx] = e_s[idx].mean()
    curve, oracle = [], []
    e_sorted = np.sort(e)
    for f in fractions:
        keep = n - int(np.floor(f * n + 1e-9))
        curve.append(vals[:keep].mean())
        oracle.append(e_sorted[:keep].mean())
    curve, oracle = np.array(curve), np.array(oracle)
    return np.trapezoid(curve, fractions), np.trapezoid(curve - oracle, fractions), curve, oracle


def test_perfect_ranking_has_zero_ause(generator):
    e = torch.rand(1000, generator=generator)
    r = sparsification(e, e * 3 + 1)  # any increasing function of the error
    assert float(r["ause"]) == pytest.approx(0.0, abs=1e-12)
    torch.testing.assert_close(r["curve"], r["oracle"])


def test_hand_computed_case():
    # 4 samples, fractions 0, 0.25, 0.5: remove 0, 1, 2 samples
    error = torch.tensor([4.0, 1.0, 3.0, 2.0])
    unc = torch.tensor([0.1, 0.9, 0.5, 0.2])  # removal order by uncertainty: 1.0, then 3.0, then 2.0
    r = sparsification(error, unc, fractions=[0.0, 0.25, 0.5])
    np.testing.assert_allclose(r["curve"].numpy(), [2.5, 3.0, 3.0])
    np.testing.assert_allclose(r["oracle"].numpy(), [2.5, 2.0, 1.5])
    assert float(r["ausc"]) == pytest.approx(0.25 * (2.5 + 3.0) / 2 + 0.25 * (3.0 + 3.0) / 2)
    assert float(r["ause"]) == pytest.approx(0.25 * (0 + 1.0) / 2 + 0.25 * (1.0 + 1.5) / 2)
    # the authors' defaults: 20 fractions 0 ... 0.95
    assert torch.allclose(
        sparsification(error, unc)["fractions"], torch.arange(20, dtype=torch.float64) * 0.05
    )


def test_constant_uncertainty_gives_a_flat_curve(generator):
    e = torch.rand(101, generator=generator)
    r = sparsification(e, torch.zeros(101))
    torch.testing.assert_close(r["curve"], torch.full((20,), float(e.double().mean()), dtype=torch.float64))


def test_gap_closed_is_one_for_the_oracle_zero_for_constant_and_negative_reversed(generator):
    e = torch.rand(500, generator=generator, dtype=torch.float64)
    assert float(sparsification(e, e)["gap_closed"]) == pytest.approx(1.0, abs=1e-12)
    flat = sparsification(e, torch.zeros(500))
    assert float(flat["gap_closed"]) == pytest.approx(0.0, abs=1e-12)
    assert float(flat["ausc_random"]) == pytest.approx(float(e.mean()) * 0.95, rel=1e-12)
    assert float(sparsification(e, -e)["gap_closed"]) < 0


def test_gap_closed_hand_computed():
    # the hand-computed case above: random = 2.5 x 0.5 = 1.25, AUSC = 1.4375, oracle = AUSC - AUSE = 1.0
    r = sparsification(
        torch.tensor([4.0, 1.0, 3.0, 2.0]), torch.tensor([0.1, 0.9, 0.5, 0.2]), fractions=[0.0, 0.25, 0.5]
    )
    assert float(r["ausc_random"]) == pytest.approx(1.25)
    assert float(r["gap_closed"]) == pytest.approx((1.25 - 1.4375) / (1.25 - 1.0))
    # all errors equal: the oracle is no better than random, the fraction is undefined
    assert torch.isnan(sparsification(torch.ones(10), torch.rand(10))["gap_closed"])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_equals_numpy_reference_on_random_data_with_ties(seed):
    g = torch.Generator().manual_seed(seed)
    n = 997
    e = torch.rand(n, generator=g).double()
    u = torch.randint(0, 50, (n,), generator=g).double()  # many ties
    fr = np.arange(20) * 0.05
    ausc, ause, curve, oracle = numpy_reference(e.numpy(), u.numpy(), fr)
    r = sparsification(e, u)
    np.testing.assert_allclose(r["curve"].numpy(), curve, rtol=1e-12)
    np.testing.assert_allclose(r["oracle"].numpy(), oracle, rtol=1e-12)
    assert float(r["ausc"]) == pytest.approx(ausc, rel=1e-12)
    assert float(r["ause"]) == pytest.approx(ause, rel=1e-10)
    rn = sparsification(e, u, normalize=True)
    np.testing.assert_allclose(rn["curve"].numpy(), curve / e.mean().item(), rtol=1e-12)


def test_merged_instances_equal_one_instance_fed_everything(generator):
    e, u = torch.rand(3000, generator=generator), torch.rand(3000, generator=generator)
    single, a, b = Sparsification(), Sparsification(), Sparsification()
    for i in range(0, 3000, 500):
        single.update(e[i : i + 500], u[i : i + 500])
        (a if i < 1500 else b).update(e[i : i + 500], u[i : i + 500])
    a.merge_state(b)
    ra, rs = a.compute(), single.compute()
    for key in ("ausc", "ause", "curve", "oracle"):
        torch.testing.assert_close(ra[key], rs[key])
    assert int(rs["num_samples"]) == 3000
    # and the pooled value is not the mean of per-half values (AUSE does not decompose)
    halves = [sparsification(e[:1500], u[:1500])["ause"], sparsification(e[1500:], u[1500:])["ause"]]
    assert float(rs["ause"]) != pytest.approx(float(sum(halves) / 2), rel=1e-9)


def test_non_finite_pairs_are_dropped_and_counted():
    m = Sparsification(fractions=[0.0, 0.5])
    m.update(torch.tensor([1.0, float("nan"), 3.0, 2.0]), torch.tensor([0.0, 1.0, float("inf"), 1.0]))
    r = m.compute()
    assert int(r["num_nonfinite"]) == 2
    assert int(r["num_samples"]) == 2
    np.testing.assert_allclose(r["curve"].numpy(), [1.5, 1.0])
    with pytest.raises(ValueError, match="1-D"):
        m.update(torch.ones(3, 2), torch.ones(3, 2))
    assert torch.isnan(Sparsification().compute()["ausc"])  # no samples: NaN, no crash
    with pytest.raises(ValueError, match="fractions"):
        Sparsification(fractions=[0.0, 1.0])


def test_works_past_two_to_the_24_samples():
    n = (1 << 24) + 1001
    g = torch.Generator().manual_seed(0)
    e = torch.rand(n, generator=g)
    r = sparsification(e, e)  # torch.quantile would refuse this size
    assert float(r["ause"]) == pytest.approx(0.0, abs=1e-9)
    assert float(r["curve"][0]) == pytest.approx(float(e.double().mean()), rel=1e-9)


def test_angular_error_deg():
    z = torch.tensor([0.0, 0.0, 1.0])
    vs = torch.tensor([[0.0, 0.0, 2.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 1.0], [1e-8, 0.0, 1.0]])
    np.testing.assert_allclose(
        angular_error_deg(vs, z.expand(5, 3)).numpy(),
        [0, 90, 180, 45, np.degrees(1e-8)],
        rtol=1e-5,
        atol=1e-9,
    )


def test_plot_writes_png(tmp_path, generator):
    e, u = torch.rand(200, generator=generator), torch.rand(200, generator=generator)
    path = tmp_path / "sub" / "sparsification.png"
    fig = plot_sparsification({"aleatoric": sparsification(e, u), "epistemic": sparsification(e, e)}, path)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(fig.axes[0].lines) == 4


def _ddp_worker(rank, world, port, e, u, out):
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    torch.set_num_threads(1)
    dist.init_process_group("gloo", rank=rank, world_size=world)
    m = Sparsification()
    m.update(e[rank::world], u[rank::world])  # uneven interleaved shards
    r = m.compute()
    out[rank] = float(r["ause"])
    dist.destroy_process_group()


def test_ddp_ranks_pool_their_samples(generator):
    e, u = torch.rand(1001, generator=generator), torch.rand(1001, generator=generator)
    port = 29500 + os.getpid() % 1000
    out = mp.Manager().dict()
    mp.spawn(_ddp_worker, args=(2, port, e, u, out), nprocs=2, join=True)
    want = float(sparsification(e, u)["ause"])
    assert out[0] == pytest.approx(want, rel=1e-12)
    assert out[1] == pytest.approx(want, rel=1e-12)


def _clustered(num_scenes: int, per_scene: int, seed: int = 0):
    """Errors with a shared per-scene part; the uncertainty sees each contact's own part only."""
    g = torch.Generator().manual_seed(seed)
    scene_part = torch.rand(num_scenes, generator=g).repeat_interleave(per_scene) * 40.0
    own = torch.rand(num_scenes * per_scene, generator=g) * 20.0
    scenes = torch.arange(num_scenes).repeat_interleave(per_scene)
    return scene_part + own, own, scenes


def test_gap_interval_of_the_oracle_and_of_a_constant_ranking_are_points():
    e, _, scenes = _clustered(12, 30)
    assert gap_interval(e, e, scenes, n_resamples=200) == pytest.approx((1.0, 1.0))
    assert gap_interval(e, torch.zeros_like(e), scenes, n_resamples=200) == pytest.approx(
        (0.0, 0.0), abs=1e-12
    )


def test_gap_interval_brackets_the_gap_and_is_wider_when_scenes_are_resampled_whole():
    e, u, scenes = _clustered(16, 40)
    gap = float(sparsification(e, u)["gap_closed"])
    lo, hi = gap_interval(e, u, scenes, n_resamples=400)
    assert lo < gap < hi
    # the same pairs, each its own group: it ignores that a scene's errors move together, so it is narrower
    lo1, hi1 = gap_interval(e, u, torch.arange(len(e)), n_resamples=400)
    assert hi1 - lo1 < 0.7 * (hi - lo)
    assert gap_interval(e, u, scenes, n_resamples=400) == (lo, hi)  # the seed fixes the draws


def test_gap_interval_bad_input():
    e, u, scenes = _clustered(4, 5)
    with pytest.raises(ValueError, match="equal length"):
        gap_interval(e, u[:-1], scenes)
    assert all(np.isnan(gap_interval(e, u, torch.zeros_like(scenes))))  # one scene: no interval
    e[0], u[1] = float("nan"), float("inf")  # non-finite pairs are dropped, as in Sparsification
    assert np.isfinite(gap_interval(e, u, scenes, n_resamples=100)).all()


@pytest.mark.parametrize("c", [0.0, 0.01, 0.083, 0.132, 0.3, 0.5, 0.6, 1.0, 1.7, 2.0])
def test_max_mean_angle_is_the_concave_envelope_found_by_linear_programming(c):
    """Brute force: maximise E[t] over distributions on a fine grid of angles subject to E[1 - cos t] = c."""
    from scipy.optimize import linprog
    from scipy.spatial import ConvexHull

    t = np.linspace(0.0, np.pi, 20001)
    pts = np.c_[1.0 - np.cos(t), t]
    v = pts[ConvexHull(pts).vertices]  # the maximum sits on the hull: an LP over its vertices
    res = linprog(-v[:, 1], A_eq=np.vstack([v[:, 0], np.ones(len(v))]), b_eq=[c, 1.0], bounds=(0, None))
    assert res.status == 0
    assert max_mean_angle_deg(c) == pytest.approx(np.degrees(-res.fun), abs=1e-3)


def test_max_mean_angle_bounds_sampled_errors_and_is_reached_by_equal_ones(generator):
    # mostly small angles, a few large ones
    angles = torch.rand(5000, generator=generator, dtype=torch.float64) ** 3 * np.pi
    c = float((1.0 - torch.cos(angles)).mean())
    assert float(torch.rad2deg(angles).mean()) <= max_mean_angle_deg(c)
    assert max_mean_angle_deg(1.0 - np.cos(np.radians(20.0))) == pytest.approx(20.0)
    with pytest.raises(ValueError, match=r"\[0, 2\]"):
        max_mean_angle_deg(-0.1)
