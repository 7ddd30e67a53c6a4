"""Approach bins and contact-grasp poses: orthogonality, coverage, round trips."""

import math

import torch

from vmfcontact.grasp import approach_bins, approach_frame, contact_grasp_to_pose, pose_to_contact_grasp


def _unit(n, g):
    return torch.nn.functional.normalize(torch.randn(n, 3, generator=g, dtype=torch.float64), dim=-1)


def test_bins_are_unit_perpendicular_and_evenly_spaced(generator):
    b = torch.cat([_unit(500, generator), torch.tensor([[0, 0, 1.0], [0, 0, -1.0]], dtype=torch.float64)])
    bins = approach_bins(b, num_bins=19)
    assert bins.shape == (502, 19, 3)
    assert torch.isfinite(bins).all()
    torch.testing.assert_close(bins.norm(dim=-1), torch.ones(502, 19, dtype=torch.float64))
    assert (bins * b[:, None]).sum(-1).abs().max() < 1e-12
    cos_step = (bins[:, 1:] * bins[:, :-1]).sum(-1)
    torch.testing.assert_close(cos_step, torch.full_like(cos_step, math.cos(math.pi / 18)))
    torch.testing.assert_close(bins[:, -1], -bins[:, 0])  # 0 and 180 degrees


def test_bins_cover_every_approach_from_above_at_its_own_baseline(generator):
    b = torch.cat([_unit(300, generator), torch.tensor([[0, 0, 1.0], [0.0, 0.6, -0.8]], dtype=torch.float64)])
    side, down = approach_frame(b)
    assert (down[:, 2] <= 1e-12).all()
    assert side[:, 2].abs().max() < 1e-12  # side horizontal, down never up
    # b and -b: the same bins in reverse order (both contacts of a pair share their approaches)
    torch.testing.assert_close(approach_bins(-b), approach_bins(b).flip(-2))
    # any approach perpendicular to b that points down or sideways lies within 5 degrees of a bin of b
    # (for a vertical b every perpendicular is horizontal and the bins cover a fixed half-turn: left out)
    b = b[b[:, 2].abs() < 0.999]
    a = torch.nn.functional.normalize(torch.linalg.cross(b, _unit(len(b), generator), dim=-1), dim=-1)
    a = torch.where(a[:, 2:] > 0, -a, a)
    best = (approach_bins(b) * a[:, None]).sum(-1).max(-1).values
    assert (best >= math.cos(math.radians(5.0)) - 1e-9).all()
    # ... and an approach from below is more than 5 degrees from every bin (the bins are not a full turn)
    up = -a
    steep = up[:, 2] > 0.5
    assert steep.sum() > 20
    assert (
        (approach_bins(b[steep]) * up[steep, None]).sum(-1).max(-1).values < math.cos(math.radians(5.0))
    ).all()


def test_pose_round_trip_and_convention(generator):
    c = torch.randn(50, 3, generator=generator, dtype=torch.float64) * 0.2
    b = _unit(50, generator)
    a = torch.nn.functional.normalize(torch.linalg.cross(b, _unit(50, generator), dim=-1), dim=-1)
    w = torch.rand(50, generator=generator, dtype=torch.float64) * 0.08
    pose = contact_grasp_to_pose(c, b, a, w)
    rot = pose[:, :3, :3]
    torch.testing.assert_close(rot.transpose(1, 2) @ rot, torch.eye(3, dtype=torch.float64).expand(50, 3, 3))
    torch.testing.assert_close(torch.linalg.det(rot), torch.ones(50, dtype=torch.float64))
    c2, b2, a2 = pose_to_contact_grasp(pose, w)
    torch.testing.assert_close(c2, c)
    torch.testing.assert_close(b2, b)
    torch.testing.assert_close(a2, a)
    # the midpoint between the fingers sits depth along the approach from the gripper origin
    mid = c + 0.5 * w[:, None] * b
    torch.testing.assert_close(pose[:, :3, 3] + 0.1034 * pose[:, :3, 2], mid)
