"""Point ops: fast implementations agree with the loop references; edge cases; bad input."""

from __future__ import annotations

import pytest
import torch

from vmfcontact import ops
from vmfcontact.ops import sampling

DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
FPS_BACKENDS = ["torch"] + (["fpsample"] if ops.fpsample_available() else [])


def _cloud(generator: torch.Generator, b: int, n: int, scale: float = 0.5) -> torch.Tensor:
    return torch.rand(b, n, 3, generator=generator) * scale


# ----------------------------------------------------------------------------------------------- FPS
@pytest.mark.parametrize("backend", FPS_BACKENDS)
@pytest.mark.parametrize("start", [0, 7, 1023])
def test_fps_fast_matches_reference(generator, backend, start):
    xyz = _cloud(generator, 2, 1024)
    ref = ops.farthest_point_sample_reference(xyz, 128, start=start)
    fast = ops.farthest_point_sample(xyz, 128, start=start, backend=backend)
    assert fast.dtype == torch.long
    assert fast.shape == (2, 128)
    assert torch.equal(ref, fast)
    assert (fast[:, 0] == start).all()


def test_fps_auto_matches_reference_large(generator):
    xyz = _cloud(generator, 1, 4096)
    assert torch.equal(ops.farthest_point_sample(xyz, 256), ops.farthest_point_sample_reference(xyz, 256))


def test_fps_reference_follows_max_min_rule(generator):
    """Brute force: each pick maximises the distance to the already-picked set."""
    xyz = _cloud(generator, 1, 200)
    idx = ops.farthest_point_sample_reference(xyz, 30)[0]
    d = torch.cdist(xyz[0].double(), xyz[0].double())
    for i in range(1, 30):
        to_set = d[:, idx[:i]].min(dim=1).values
        assert to_set[idx[i]] == pytest.approx(to_set.max().item(), rel=1e-6)
    assert len(set(idx.tolist())) == 30


@pytest.mark.parametrize("backend", FPS_BACKENDS)
def test_fps_duplicate_points(generator, backend):
    base = _cloud(generator, 1, 50)
    xyz = base.repeat_interleave(3, dim=1)  # every point three times, in a row
    ref = ops.farthest_point_sample_reference(xyz, 60)
    fast = ops.farthest_point_sample(xyz, 60, backend=backend)
    assert torch.equal(ref, fast)
    # the first 50 picks cover the 50 distinct positions, each by its lowest index (ties -> lowest)
    assert sorted((fast[0, :50] // 3).tolist()) == list(range(50))
    assert (fast[0, :50] % 3 == 0).all()


@pytest.mark.parametrize("backend", FPS_BACKENDS)
def test_fps_batch_of_one_and_m_equals_n(generator, backend):
    xyz = _cloud(generator, 1, 64)
    idx = ops.farthest_point_sample(xyz, 64, backend=backend)
    assert idx.shape == (1, 64)
    assert sorted(idx[0].tolist()) == list(range(64))


def test_fps_bad_input(generator):
    xyz = _cloud(generator, 2, 100)
    with pytest.raises(ValueError, match="m"):
        ops.farthest_point_sample(xyz, 101)
    with pytest.raises(ValueError, match="m"):
        ops.farthest_point_sample(xyz, 0)
    with pytest.raises(ValueError, match="xyz"):
        ops.farthest_point_sample(xyz.transpose(1, 2), 10)
    with pytest.raises(ValueError, match="xyz"):
        ops.farthest_point_sample(xyz[0], 10)
    bad = xyz.clone()
    bad[1, 3, 0] = float("nan")
    with pytest.raises(ValueError, match="xyz"):
        ops.farthest_point_sample(bad, 10)
    with pytest.raises(ValueError, match="start"):
        ops.farthest_point_sample(xyz, 10, start=100)
    with pytest.raises(ValueError, match="backend"):
        ops.farthest_point_sample(xyz, 10, backend="bucket")


@pytest.mark.parametrize("device", DEVICES)
def test_queries_on_device(generator, device):
    xyz = _cloud(generator, 2, 1024)
    centers = xyz[:, ::9]
    ref = ops.ball_query_reference(xyz, centers, 0.05, 16)
    assert torch.equal(ops.ball_query(xyz.to(device), centers.to(device), 0.05, 16).cpu(), ref)
    d, i = ops.knn(xyz.to(device), centers.to(device), 4)
    assert torch.equal(i.cpu().sort(-1).values, ops.knn_reference(xyz, centers, 4)[1].sort(-1).values)


@pytest.mark.parametrize("device", DEVICES)
def test_fps_torch_path_on_device(generator, device):
    xyz = _cloud(generator, 2, 512)
    ref = ops.farthest_point_sample_reference(xyz, 64)
    out = ops.farthest_point_sample(xyz.to(device), 64)
    assert out.device.type == device
    assert torch.equal(out.cpu(), ref)


def test_fps_auto_uses_torch_without_fpsample(generator, monkeypatch):
    xyz = _cloud(generator, 1, 300)
    monkeypatch.setattr(sampling, "_fpsample", None)
    assert not sampling.fpsample_available()
    assert torch.equal(ops.farthest_point_sample(xyz, 40), ops.farthest_point_sample_reference(xyz, 40))
    with pytest.raises(ValueError, match="fpsample"):
        ops.farthest_point_sample(xyz, 40, backend="fpsample")


# ----------------------------------------------------------------------------------------- ball query
METHODS = ["dense", "sorted", "scan", "auto"]


@pytest.mark.parametrize("first_block", [1, 7, 64, 10_000])
@pytest.mark.parametrize("order", ["random", "sorted_x"])
def test_ball_query_scan_blocks_match_reference(generator, first_block, order):
    """The scanning query: any first block (many doubling rounds or one), random and spatially ordered
    clouds, centres retiring at different rounds (k hits), and centres with no point inside."""
    xyz = _cloud(generator, 2, 1500)
    if order == "sorted_x":
        xyz = torch.gather(xyz, 1, xyz[..., :1].argsort(1).expand(-1, -1, 3))
    centers = ops.gather_points(xyz, ops.farthest_point_sample(xyz, 100))
    centers = torch.cat([centers, centers[:, :5] + 5.0], 1)  # far away: the nearest point
    for radius, k in ((0.03, 8), (0.1, 32), (0.5, 4)):
        ref = ops.ball_query_reference(xyz, centers, radius, k)
        assert torch.equal(
            ops.ball_query(xyz, centers, radius, k, method="scan", first_block=first_block), ref
        )


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("radius", [0.01, 0.05, 0.2])
def test_ball_query_fast_matches_reference(generator, radius, method):
    xyz = _cloud(generator, 2, 2048)
    centers = ops.gather_points(xyz, ops.farthest_point_sample(xyz, 128))
    ref = ops.ball_query_reference(xyz, centers, radius, 16)
    fast = ops.ball_query(xyz, centers, radius, 16, chunk_elems=50_000, method=method)  # many chunks
    assert torch.equal(ref, fast)


@pytest.mark.parametrize("method", METHODS)
def test_ball_query_boundaries_far_offsets_and_grids(generator, method):
    # a regular grid with spacing == radius: many points exactly on the sphere (excluded: strict <)
    g = torch.arange(12, dtype=torch.float32) * 0.05
    grid = torch.stack(torch.meshgrid(g, g, g[:4], indexing="ij"), dim=-1).reshape(1, -1, 3)
    centers = grid[:, ::7]
    ref = ops.ball_query_reference(grid, centers, 0.05, 8)
    assert torch.equal(ops.ball_query(grid, centers, 0.05, 8, method=method), ref)
    # a scene far from the origin (rounding of the sorted path's x-window)
    far = _cloud(generator, 1, 1500) + torch.tensor([250.0, -80.0, 3.0])
    c = far[:, ::11] + 0.01
    assert torch.equal(
        ops.ball_query(far, c, 0.03, 12, method=method), ops.ball_query_reference(far, c, 0.03, 12)
    )


def test_ball_query_semantics(generator):
    xyz = _cloud(generator, 1, 1024)
    centers = xyz[:, :64]
    radius, k = 0.06, 8
    idx = ops.ball_query(xyz, centers, radius, k)
    d2 = ops.square_distance(centers, xyz)
    for j in range(64):
        inside = torch.nonzero(d2[0, j] < radius**2).flatten()
        expect = inside[:k].tolist()
        got = idx[0, j].tolist()
        assert got[: len(expect)] == expect  # first k in index order
        assert all(v == expect[0] for v in got[len(expect) :])  # padded with the first found


@pytest.mark.parametrize("method", METHODS)
def test_ball_query_empty_radius_gives_nearest(generator, method):
    xyz = _cloud(generator, 2, 500)
    centers = torch.tensor([[[5.0, 5.0, 5.0], [-3.0, 0.1, 0.2]], [[0.2, 0.2, 9.0], [0.25, 0.25, 0.25]]])
    idx = ops.ball_query(xyz, centers, 0.01, 4, method=method)
    nearest = ops.square_distance(centers, xyz).argmin(dim=-1)
    assert torch.equal(idx, nearest.unsqueeze(-1).expand(-1, -1, 4))
    assert torch.equal(idx, ops.ball_query_reference(xyz, centers, 0.01, 4))


@pytest.mark.parametrize("method", METHODS)
def test_ball_query_no_centres(generator, method):
    xyz = _cloud(generator, 2, 50)
    assert ops.ball_query(xyz, xyz[:, :0], 0.1, 4, method=method).shape == (2, 0, 4)


@pytest.mark.parametrize("method", METHODS)
def test_ball_query_duplicates_and_k_above_n(generator, method):
    xyz = _cloud(generator, 1, 20).repeat(1, 2, 1)  # 40 points, each position twice
    centers = xyz[:, :5]
    fast = ops.ball_query(xyz, centers, 10.0, 64, method=method)  # every point inside, k > N
    assert fast.shape == (1, 5, 64)
    assert fast[0, 0, :40].tolist() == list(range(40))
    assert (fast[0, :, 40:] == 0).all()
    assert torch.equal(fast, ops.ball_query_reference(xyz, centers, 10.0, 64))


def test_ball_query_bad_input(generator):
    xyz = _cloud(generator, 2, 50)
    with pytest.raises(ValueError, match="radius"):
        ops.ball_query(xyz, xyz, 0.0, 4)
    with pytest.raises(ValueError, match="radius"):
        ops.ball_query(xyz, xyz, float("nan"), 4)
    with pytest.raises(ValueError, match="k"):
        ops.ball_query(xyz, xyz, 0.1, 0)
    with pytest.raises(ValueError, match="centers"):
        ops.ball_query(xyz, xyz[..., :2], 0.1, 4)
    with pytest.raises(ValueError, match="batch"):
        ops.ball_query(xyz, xyz[:1], 0.1, 4)
    with pytest.raises(ValueError, match="method"):
        ops.ball_query(xyz, xyz, 0.1, 4, method="kdtree")
    bad = xyz.clone()
    bad[0, 0, 0] = float("inf")
    with pytest.raises(ValueError, match="xyz"):
        ops.ball_query(bad, xyz, 0.1, 4)


# ------------------------------------------------------------------------------------------------ knn
def test_knn_fast_matches_reference(generator):
    xyz = _cloud(generator, 2, 2048)
    centers = _cloud(generator, 2, 100)
    d_ref, i_ref = ops.knn_reference(xyz, centers, 12)
    d_fast, i_fast = ops.knn(xyz, centers, 12, chunk_elems=30_000)
    assert torch.equal(i_ref.sort(-1).values, i_fast.sort(-1).values)
    assert torch.equal(d_ref, d_fast)
    assert (d_fast[..., 1:] >= d_fast[..., :-1]).all()
    assert torch.allclose(d_fast, ops.square_distance(centers, xyz).gather(-1, i_fast))


def test_knn_self_is_nearest_and_batch_of_one(generator):
    xyz = _cloud(generator, 1, 300)
    d, i = ops.knn(xyz, xyz, 1)
    assert torch.equal(i[0, :, 0], torch.arange(300))
    assert (d == 0).all()


def test_knn_bad_input(generator):
    xyz = _cloud(generator, 1, 10)
    with pytest.raises(ValueError, match="k"):
        ops.knn(xyz, xyz, 11)
    with pytest.raises(ValueError, match="xyz"):
        ops.knn(torch.zeros(1, 10, 3, dtype=torch.long), xyz, 2)


# -------------------------------------------------------------------------------- gather / interpolation
def test_gather_and_group_points(generator):
    f = torch.randn(2, 30, 5, generator=generator, requires_grad=True)
    idx = torch.randint(0, 30, (2, 7, 4), generator=generator)
    out = ops.group_points(f, idx)
    assert out.shape == (2, 7, 4, 5)
    for b in range(2):
        assert torch.equal(out[b], f[b][idx[b]])
    out.sum().backward()
    counts = torch.stack([torch.bincount(idx[b].flatten(), minlength=30) for b in range(2)]).float()
    assert torch.allclose(f.grad, counts.unsqueeze(-1).expand(-1, -1, 5))
    with pytest.raises(ValueError, match="index"):
        ops.gather_points(f, idx[:1])


def test_three_nn_interpolate_matches_reference_and_is_exact_at_sources(generator):
    xyz = _cloud(generator, 2, 600)
    src = ops.gather_points(xyz, ops.farthest_point_sample(xyz, 80))
    feats = torch.randn(2, 80, 6, generator=generator)
    fast = ops.three_nn_interpolate(xyz, src, feats)
    ref = ops.three_nn_interpolate_reference(xyz, src, feats)
    assert torch.allclose(fast, ref, atol=1e-6)
    at_src = ops.three_nn_interpolate(src, src, feats)
    assert torch.allclose(at_src, feats, atol=1e-4)
    const = ops.three_nn_interpolate(xyz, src, torch.ones(2, 80, 1))
    assert torch.allclose(const, torch.ones_like(const))


def test_three_nn_interpolate_bad_input(generator):
    xyz = _cloud(generator, 1, 10)
    with pytest.raises(ValueError, match="source_features"):
        ops.three_nn_interpolate(xyz, xyz, torch.zeros(1, 9, 4))
    with pytest.raises(ValueError, match="k"):
        ops.three_nn_interpolate(xyz, xyz[:, :2], torch.zeros(1, 2, 4))
