"""Local surface descriptor: the vectorised version against the loop reference, and closed-form shapes."""

import math

import pytest
import torch

from vmfcontact.geometry.descriptors import (
    descriptor_dim,
    local_shape_descriptor,
    local_shape_descriptor_reference,
)


@pytest.fixture
def cloud():
    g = torch.Generator().manual_seed(0)
    xyz = torch.rand(2, 300, 3, generator=g) * 0.05
    n = torch.nn.functional.normalize(torch.randn(2, 300, 3, generator=g), dim=-1)
    idx = torch.randint(0, 300, (2, 17), generator=g)
    return xyz, n, idx


def test_fast_equals_reference(cloud):
    xyz, n, idx = cloud
    radii = (0.005, 0.01, 0.02)
    fast = local_shape_descriptor(xyz, n, idx, radii, k=24)
    ref = local_shape_descriptor_reference(xyz, n, idx, radii, k=24)
    assert fast.shape == (2, 17, descriptor_dim(radii)) == ref.shape
    torch.testing.assert_close(fast.double(), ref, atol=2e-5, rtol=1e-4)


def test_plane_line_and_sign_of_normals():
    # a 21 x 21 grid (1 mm) in z = 0 with normals +z or -z at random: a plane whatever the normals' signs
    u = torch.linspace(-0.01, 0.01, 21)
    grid = torch.stack(torch.meshgrid(u, u, indexing="ij"), -1).reshape(-1, 2)
    xyz = torch.cat([grid, torch.zeros(len(grid), 1)], -1)[None]
    signs = torch.where(torch.arange(len(grid)) % 3 == 0, -1.0, 1.0)
    n = torch.stack([torch.zeros(len(grid)), torch.zeros(len(grid)), signs], -1)[None]
    centre = torch.tensor([[220]])  # the grid's middle point
    d = local_shape_descriptor(xyz, n, centre, (0.0035,), k=64)[0, 0]
    assert d[0] == pytest.approx(0.5, abs=1e-6)
    assert d[1] == pytest.approx(0.0, abs=1e-6)  # isotropic plane
    assert d[2] == pytest.approx(0.0, abs=1e-6)  # normals do not turn (sign ignored)
    assert d[3] == pytest.approx(math.log1p(37))  # points of a 1 mm grid strictly within 3.5 mm: 37
    line = torch.stack([torch.linspace(0, 0.02, 41), torch.zeros(41), torch.zeros(41)], -1)[None]
    d = local_shape_descriptor(line, n[:, :41], torch.tensor([[20]]), (0.005,), k=16)[0, 0]
    assert d[0] == pytest.approx(0.0, abs=1e-6)
    assert d[1] == pytest.approx(0.0, abs=1e-6)


def test_bad_inputs_are_named(cloud):
    xyz, n, idx = cloud
    with pytest.raises(ValueError, match="radii"):
        local_shape_descriptor(xyz, n, idx, (0.01, -1.0))
    with pytest.raises(ValueError, match="xyz and normals"):
        local_shape_descriptor(xyz, n[:, :10], idx)
    with pytest.raises(ValueError, match="k must be"):
        local_shape_descriptor(xyz, n, idx, k=1000)
