"""Geometric self-attention: 3-D RoPE properties, translation invariance, equivariance, gradients."""

from __future__ import annotations

import pytest
import torch

from vmfcontact.nn.attention import GeometricSelfAttention, RotaryPositionEncoding3D


def _inputs(generator, b=2, n=64, m=16, c=24, cc=10):
    xyz = torch.rand(b, n, 3, generator=generator)
    feats = torch.randn(b, n, c, generator=generator)
    cxyz = torch.rand(b, m, 3, generator=generator)
    cfeats = torch.randn(b, m, cc, generator=generator)
    return xyz, feats, cxyz, cfeats


def test_rope_preserves_norm_and_depends_on_relative_position(generator):
    rope = RotaryPositionEncoding3D(12, min_wavelength=0.05, max_wavelength=1.0)
    q = torch.randn(1, 1, 5, 12, generator=generator)
    k = torch.randn(1, 1, 5, 12, generator=generator)
    p1 = torch.rand(1, 5, 3, generator=generator)
    p2 = torch.rand(1, 5, 3, generator=generator)
    rq = rope.rotate(q, *rope.angles(p1))
    assert torch.allclose(rq.norm(dim=-1), q.norm(dim=-1), atol=1e-5)
    assert not torch.allclose(rq, q, atol=1e-3)
    t = torch.tensor([0.3, -0.7, 1.1])
    logits = rq @ rope.rotate(k, *rope.angles(p2)).transpose(-1, -2)
    shifted = rope.rotate(q, *rope.angles(p1 + t)) @ rope.rotate(k, *rope.angles(p2 + t)).transpose(-1, -2)
    assert torch.allclose(logits, shifted, atol=1e-4)


def test_rope_rejects_bad_head_dim():
    with pytest.raises(ValueError, match="head_dim"):
        RotaryPositionEncoding3D(8)
    with pytest.raises(ValueError, match="wavelength"):
        RotaryPositionEncoding3D(6, min_wavelength=1.0, max_wavelength=0.1)


def test_attention_shapes_translation_invariance_and_geometry_sensitivity(generator):
    torch.manual_seed(0)
    att = GeometricSelfAttention(dim=24, coarse_dim=10, num_layers=2, num_heads=2).eval()
    xyz, feats, cxyz, cfeats = _inputs(generator)
    out = att(xyz, feats, cxyz, cfeats)
    assert out.shape == (2, 64, 24)
    assert torch.isfinite(out).all()
    t = torch.tensor([0.5, -1.0, 2.0])
    assert torch.allclose(att(xyz + t, feats, cxyz + t, cfeats), out, atol=1e-4)
    moved = xyz.clone()
    moved[:, :8] += 0.3  # change the relative geometry: the output must change
    assert not torch.allclose(att(moved, feats, cxyz, cfeats), out, atol=1e-3)


def test_attention_is_permutation_equivariant(generator):
    att = GeometricSelfAttention(dim=12, coarse_dim=10, num_layers=1, num_heads=2).eval()
    xyz, feats, cxyz, cfeats = _inputs(generator, c=12)
    perm = torch.randperm(64, generator=generator)
    out = att(xyz, feats, cxyz, cfeats)
    out_p = att(xyz[:, perm], feats[:, perm], cxyz, cfeats)
    assert torch.allclose(out_p, out[:, perm], atol=1e-5)


def test_attention_gradients_reach_every_parameter(generator):
    att = GeometricSelfAttention(dim=12, coarse_dim=10, num_layers=2, num_heads=2)
    xyz, feats, cxyz, cfeats = _inputs(generator, c=12)
    feats.requires_grad_(True)
    (att(xyz, feats, cxyz, cfeats) * torch.randn(2, 64, 12, generator=generator)).sum().backward()
    missing = [n for n, p in att.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0]
    assert not missing
    assert feats.grad is not None
    assert feats.grad.abs().sum() > 0


def test_attention_bad_arguments(generator):
    with pytest.raises(ValueError, match="num_heads"):
        GeometricSelfAttention(dim=24, coarse_dim=4, num_heads=5)
    with pytest.raises(ValueError, match="head_dim"):
        GeometricSelfAttention(dim=16, coarse_dim=4, num_heads=2)
    att = GeometricSelfAttention(dim=12, coarse_dim=10, num_layers=1, num_heads=2)
    xyz, feats, cxyz, cfeats = _inputs(generator, c=12)
    with pytest.raises(ValueError, match="features"):
        att(xyz, feats[:, :10], cxyz, cfeats)
    with pytest.raises(ValueError, match="coarse"):
        att(xyz, feats, cxyz[:, :3], cfeats)


def test_default_is_paper_size():
    att = GeometricSelfAttention(coarse_dim=64)
    assert att.layers[0].self_attn.head_dim == 30
    assert att.norm_out.normalized_shape == (240,)
