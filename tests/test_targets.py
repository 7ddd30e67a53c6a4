"""Matching and patch targets against brute force."""

import pytest
import torch

from vmfcontact.data.targets import match_grasps, surface_patches


def test_matching_is_nearest_within_radius(generator):
    B, M, G = 2, 40, 15
    contacts = torch.rand(B, M, 3, generator=generator) * 0.1
    gt = torch.rand(B, G, 3, generator=generator) * 0.1
    base = torch.nn.functional.normalize(torch.randn(B, G, 3, generator=generator), dim=-1)
    appr = torch.nn.functional.normalize(torch.randn(B, G, 3, generator=generator), dim=-1)
    width = torch.rand(B, G, generator=generator) * 0.08
    mask = torch.rand(B, G, generator=generator) > 0.3
    t = match_grasps(contacts, gt, base, appr, width, mask, radius=0.02)
    for b in range(B):
        for m in range(M):
            d = (gt[b] - contacts[b, m]).norm(dim=-1)
            d[~mask[b]] = float("inf")
            j = int(d.argmin())
            ok = bool(d[j] <= 0.02)
            assert bool(t.matched[b, m]) == ok
            if ok:
                assert int(t.gt_index[b, m]) == j
                torch.testing.assert_close(t.baseline[b, m], base[b, j])
                torch.testing.assert_close(t.width[b, m], width[b, j])


def test_consistent_matching_is_nearest_consistent_within_radius(generator):
    B, M, G = 2, 60, 20
    contacts = torch.rand(B, M, 3, generator=generator) * 0.05
    gt = torch.rand(B, G, 3, generator=generator) * 0.05
    base = torch.nn.functional.normalize(torch.randn(B, G, 3, generator=generator), dim=-1)
    inward = torch.nn.functional.normalize(torch.randn(B, M, 3, generator=generator), dim=-1)
    appr = torch.nn.functional.normalize(torch.randn(B, G, 3, generator=generator), dim=-1)
    width = torch.rand(B, G, generator=generator) * 0.08
    mask = torch.rand(B, G, generator=generator) > 0.2
    t = match_grasps(
        contacts, gt, base, appr, width, mask, radius=0.02, inward=inward, max_angle_deg=60.0, candidates=G
    )
    n_matched = 0
    for b in range(B):
        for m in range(M):
            d = (gt[b] - contacts[b, m]).norm(dim=-1)
            d[~mask[b] | ((base[b] @ inward[b, m]) < 0.5)] = float("inf")
            j = int(d.argmin())
            ok = bool(d[j] <= 0.02)
            assert bool(t.matched[b, m]) == ok
            if ok:
                n_matched += 1
                assert int(t.gt_index[b, m]) == j
                torch.testing.assert_close(t.distance[b, m], d[j])
                assert float(base[b, j] @ inward[b, m]) >= 0.5
    assert 0 < n_matched < B * M  # the test exercises both outcomes
    # without the test of consistency, more contacts match (the nearest entry, whatever its baseline)
    plain = match_grasps(contacts, gt, base, appr, width, mask, radius=0.02)
    assert plain.matched.sum() > t.matched.sum()


def test_matching_with_no_ground_truth():
    t = match_grasps(
        torch.rand(1, 5, 3),
        torch.zeros(1, 0, 3),
        torch.zeros(1, 0, 3),
        torch.zeros(1, 0, 3),
        torch.zeros(1, 0),
        torch.zeros(1, 0, dtype=torch.bool),
    )
    assert not t.matched.any()
    assert t.baseline.shape == (1, 5, 3)


def test_surface_patches(generator):
    gt = torch.rand(1, 300, 3, generator=generator) * 0.1
    c = torch.rand(1, 7, 3, generator=generator) * 0.1
    pts, mask = surface_patches(c, gt, k=10, radius=0.03)
    assert pts.shape == (1, 7, 10, 3)
    assert mask.shape == (1, 7, 10)
    for m in range(7):
        d = (gt[0] - c[0, m]).norm(dim=-1)
        want = set(torch.nonzero(d < 0.03).flatten().tolist())
        got_d = (pts[0, m] - c[0, m]).norm(dim=-1)
        assert (got_d[mask[0, m]] <= 0.03 + 1e-6).all()
        assert int(mask[0, m].sum()) == min(10, len(want))


@pytest.mark.parametrize("radius", [0.005, 0.02, 1.0])
def test_surface_patches_kdtree_matches_reference(generator, radius):
    """Same masked-in neighbour sets as the all-distances reference (and the same distances), for patches
    with no, some and more than k surface points within the radius."""
    from vmfcontact.data.targets import surface_patches_reference

    gt = torch.rand(3, 2048, 3, generator=generator) * torch.tensor([0.3, 0.3, 0.1])
    c = torch.cat(
        [
            gt[:, :200] + 0.002 * torch.randn(3, 200, 3, generator=generator),
            torch.rand(3, 40, 3, generator=generator) + 1.0,
        ],
        1,
    )
    pts, mask = surface_patches(c, gt, k=32, radius=radius, method="kdtree")
    rpts, rmask = surface_patches_reference(c, gt, k=32, radius=radius)
    assert pts.shape == rpts.shape
    assert mask.shape == rmask.shape
    assert torch.equal(mask.sum(-1), rmask.sum(-1))
    assert 0 < int(mask.sum()) < mask.numel()
    for b in range(3):
        for m in range(c.shape[1]):
            got = {tuple(p) for p in pts[b, m][mask[b, m]].tolist()}
            want = {tuple(p) for p in rpts[b, m][rmask[b, m]].tolist()}
            assert got == want
    # nearest first, like the reference
    d = (pts - c.unsqueeze(2)).norm(dim=-1).masked_fill(~mask, float("inf"))
    assert bool((d[..., 1:] >= d[..., :-1]).all())


def test_consistent_candidates_are_the_entries_match_grasps_chooses_from():
    """The first accepted candidate of each contact is the ground-truth entry match_grasps takes, and a
    contact with none accepted is unmatched (random contacts, ground truth and normals; brute force)."""
    from vmfcontact.grasp import consistent_candidates, match_grasps

    torch.manual_seed(0)
    contacts, gt = torch.rand(2, 50, 3) * 0.05, torch.rand(2, 40, 3) * 0.05
    base = torch.nn.functional.normalize(torch.randn(2, 40, 3), dim=-1)
    inward = torch.nn.functional.normalize(torch.randn(2, 50, 3), dim=-1)
    mask = torch.rand(2, 40) > 0.2
    args = (contacts, gt, base, mask, 0.01, inward, 60.0)
    d2, idx, nb, ok = consistent_candidates(*args, candidates=32)
    t = match_grasps(*args[:3], torch.zeros(2, 40, 3), torch.zeros(2, 40), mask, 0.01, inward, 60.0)
    torch.testing.assert_close(nb, torch.stack([base[i][idx[i]] for i in range(2)]))
    for i in range(2):
        for j in range(50):
            dist = (gt[i] - contacts[i, j]).norm(dim=-1)
            good = mask[i] & (dist <= 0.01) & ((base[i] * inward[i, j]).sum(-1) >= 0.5)
            assert bool(ok[i, j].any()) == bool(good.any()) == bool(t.matched[i, j])
            if good.any():
                first = idx[i, j][ok[i, j]][0]
                assert int(first) == int(dist.masked_fill(~good, 1e9).argmin())
