"""Approach bins and contact-grasp poses: orthogonality, coverage, round trips."""

import math

import torch

from vmfcontact.geometry import approach_bins, bin_reference, contact_grasp_to_pose, pose_to_contact_grasp


def _unit(n, g):
    return torch.nn.functional.normalize(torch.randn(n, 3, generator=g, dtype=torch.float64), dim=-1)


def test_bins_are_unit_perpendicular_and_evenly_spaced(generator):
    b = torch.cat([_unit(500, generator), torch.tensor([[0, 0, 1.0], [0, 0, -1.0]], dtype=torch.float64)])
    bins = approach_bins(b, num_bins=19)
    assert bins.shape == (502, 19, 3) and torch.isfinite(bins).all()
    torch.testing.assert_close(bins.norm(dim=-1), torch.ones(502, 19, dtype=torch.float64))
    assert (bins * b[:, None]).sum(-1).abs().max() < 1e-12
    cos_step = (bins[:, 1:] * bins[:, :-1]).sum(-1)
    torch.testing.assert_close(cos_step, torch.full_like(cos_step, math.cos(math.pi / 18)))
    torch.testing.assert_close(bins[:, -1], -bins[:, 0])  # 0 and 180 degrees


def test_reference_is_even_and_pairs_cover_every_approach(generator):
    b = _unit(300, generator)
    torch.testing.assert_close(bin_reference(b), bin_reference(-b))
    # any approach perpendicular to b lies within 5 degrees of a bin of b or of -b
    a = torch.nn.functional.normalize(torch.linalg.cross(b, _unit(300, generator), dim=-1), dim=-1)
    best = torch.maximum(
        (approach_bins(b) * a[:, None]).sum(-1).max(-1).values, (approach_bins(-b) * a[:, None]).sum(-1).max(-1).values
    )
    assert (best >= math.cos(math.radians(5.0)) - 1e-9).all()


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
