"""Encoders: built from their config files (tiny overrides), one interface, shapes, gradients, determinism."""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate
from omegaconf import OmegaConf

from vmfcontact import CONF_DIR
from vmfcontact.nn.encoders import EncoderOutput, PointNet2Encoder, PointNeXtEncoder, SPoTrEncoder
from vmfcontact.ops import gather_points

CONF = Path(CONF_DIR) / "encoder"
# the encoders at scale=tiny, as train.py composes them (conf/encoder_scale/<encoder>_tiny.yaml), and the
# settings each test case adds on top
TINY = {
    "pointnet2": ("pointnet2", {}),
    "pointnext": ("pointnext", {"variant": "b"}),  # the tiny PointNeXt is an S; B's blocks too
    "pointnext_s": ("pointnext", {}),
    "spotr": ("spotr", {}),
}
CLASSES = {"pointnet2": PointNet2Encoder, "pointnext": PointNeXtEncoder, "spotr": SPoTrEncoder}


def tiny_config(encoder: str):
    """``encoder=<encoder> scale=tiny``'s encoder config."""
    with initialize_config_dir(CONF_DIR, version_base="1.3"):
        return compose("train", [f"encoder={encoder}", "scale=tiny"]).encoder


def build(name: str, **extra):
    encoder, case = TINY[name]
    cfg = OmegaConf.merge(tiny_config(encoder), case, extra)
    torch.manual_seed(0)
    return instantiate(cfg)


def test_every_encoder_has_a_tiny_a_cpu_and_a_paper_scale():
    names = sorted(p.stem for p in CONF.glob("*.yaml"))
    scales = Path(CONF_DIR) / "encoder_scale"
    assert names == sorted(CLASSES)
    for name in names:
        for scale in ("tiny", "cpu", "paper"):
            assert (scales / f"{name}_{scale}.yaml").is_file(), (name, scale)


def test_an_encoder_without_a_tiny_form_is_a_composition_error(tmp_path):
    """A new encoder that has no conf/encoder_scale/<encoder>_tiny.yaml fails at compose time under
    scale=tiny (it does not silently run at paper size)."""
    from hydra.errors import MissingConfigException

    conf = tmp_path / "conf"
    shutil.copytree(CONF_DIR, conf)
    shutil.copy(conf / "encoder" / "pointnext.yaml", conf / "encoder" / "newnet.yaml")
    shutil.copy(conf / "encoder_scale" / "pointnext_paper.yaml", conf / "encoder_scale" / "newnet_paper.yaml")
    with initialize_config_dir(str(conf), version_base="1.3"):
        assert compose("train", ["encoder=newnet"]).encoder.num_contacts == 2000
        with pytest.raises(MissingConfigException, match="newnet_tiny"):
            compose("train", ["encoder=newnet", "scale=tiny"])


def _scene(generator: torch.Generator, b: int = 2, n: int = 2048) -> torch.Tensor:
    """A tabletop-like cloud in metres: a 0.6 m plane plus two boxes."""
    plane = torch.rand(b, n // 2, 3, generator=generator) * torch.tensor([0.6, 0.6, 0.0])
    box = torch.rand(b, n - n // 2, 3, generator=generator) * torch.tensor([0.08, 0.1, 0.12])
    box[:, : box.shape[1] // 2] += torch.tensor([0.1, 0.2, 0.0])
    box[:, box.shape[1] // 2 :] += torch.tensor([0.4, 0.3, 0.0])
    return torch.cat([plane, box], dim=1)


@pytest.mark.parametrize("name", ["pointnet2", "pointnext", "spotr"])
def test_config_file_alone_builds_paper_scale(name):
    enc = instantiate(OmegaConf.load(CONF / f"{name}.yaml"))
    assert isinstance(enc, CLASSES[name])
    assert enc.num_contacts == 2000
    assert enc.out_dim == 240
    assert enc.attention is not None


@pytest.mark.parametrize("name", list(TINY))
def test_encoder_interface_shapes_and_gather(generator, name):
    enc = build(name)
    xyz = _scene(generator)
    t0 = time.perf_counter()
    out = enc(xyz)
    elapsed = time.perf_counter() - t0
    assert isinstance(out, EncoderOutput)
    assert out.xyz.shape == (2, 256, 3)
    assert out.features.shape == (2, 256, 24)
    assert out.index.shape == (2, 256)
    assert out.index.dtype == torch.long
    assert out.coarse_xyz.dim() == 3
    assert out.coarse_xyz.shape[-1] == 3
    assert out.coarse_features.shape[:2] == out.coarse_xyz.shape[:2]
    assert torch.equal(out.xyz, gather_points(xyz, out.index))
    for b in range(2):
        assert len(set(out.index[b].tolist())) == 256  # FPS picks distinct points
    for t in (out.features, out.coarse_features, out.coarse_xyz):
        assert torch.isfinite(t).all()
    assert elapsed < 30.0, f"forward on N=2048 took {elapsed:.1f} s"


@pytest.mark.parametrize("name", list(TINY))
def test_encoder_gradients_reach_every_parameter(generator, name):
    enc = build(name).train()
    out = enc(_scene(generator))
    weights = torch.randn(out.features.shape, generator=generator)
    (out.features * weights).sum().backward()
    missing = [n for n, p in enc.named_parameters() if p.grad is None or not torch.isfinite(p.grad).all()]
    zero = [n for n, p in enc.named_parameters() if p.grad is not None and not p.grad.abs().sum() > 0]
    assert not missing, missing
    assert not zero, zero


@pytest.mark.parametrize("name", list(TINY))
def test_encoder_eval_is_deterministic_and_batch_of_one(generator, name):
    enc = build(name)
    xyz = _scene(generator)
    enc.train()
    enc(xyz)  # move batch-norm statistics off their initial values
    enc.eval()
    with torch.no_grad():
        a, b = enc(xyz), enc(xyz)
        single = enc(xyz[1:2])
    assert torch.equal(a.features, b.features)
    assert torch.equal(a.index, b.index)
    assert torch.equal(single.index[0], a.index[1])
    assert torch.allclose(single.features[0], a.features[1], atol=1e-5)  # eval: samples independent


@pytest.mark.parametrize("name", ["pointnet2", "pointnext", "spotr"])
def test_encoder_without_attention(generator, name):
    enc = build(name, attention=False)
    assert enc.attention is None
    out = enc(_scene(generator, b=1))
    assert out.features.shape == (1, 256, 24)


@pytest.mark.parametrize("name", ["pointnet2", "pointnext", "spotr"])
def test_encoder_bad_input(generator, name):
    enc = build(name)
    with pytest.raises(ValueError, match="num_contacts"):
        enc(_scene(generator, b=1, n=200))
    with pytest.raises(ValueError, match="xyz"):
        enc(_scene(generator, b=1).transpose(1, 2))
    bad = _scene(generator, b=1)
    bad[0, 5, 1] = float("nan")
    with pytest.raises(ValueError, match="xyz"):
        enc(bad)


def test_encoder_bad_configuration():
    with pytest.raises(ValueError, match="npoints"):
        PointNet2Encoder(num_contacts=100, npoints=[512, 128])
    with pytest.raises(ValueError, match="variant"):
        PointNeXtEncoder(variant="xl")
    with pytest.raises(ValueError, match="blocks"):
        SPoTrEncoder(blocks=[1, 1], strides=[4, 2, 2])
    with pytest.raises(ValueError, match="num_contacts"):
        SPoTrEncoder(num_contacts=0)


@pytest.mark.parametrize("train", [True, False])
def test_linear_bn_act_grouped_matches_concatenation(generator, train):
    """The split first layer of the grouped MLPs (features projected before the gather) equals the layer
    on the concatenation ``[dp, f_j]``: values, gradients, and the batch-norm statistics."""
    from vmfcontact.nn.encoders.base import LinearBNAct
    from vmfcontact.ops import gather_points

    torch.manual_seed(0)
    a, b = LinearBNAct(3 + 8, 16), LinearBNAct(3 + 8, 16)
    b.load_state_dict(a.state_dict())
    a.train(train), b.train(train)
    feats = torch.randn(2, 50, 8, generator=generator, requires_grad=True)
    index = torch.randint(0, 50, (2, 20, 6), generator=generator)
    dp = torch.randn(2, 20, 6, 3, generator=generator)
    got = a.forward_grouped(dp, feats, index)
    want = b(torch.cat([dp, gather_points(feats, index)], -1))
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)
    assert float(got.abs().max()) > 0.1
    w = torch.randn(got.shape, generator=generator)
    ga = torch.autograd.grad((got * w).sum(), [feats, *a.parameters()])
    gb = torch.autograd.grad((want * w).sum(), [feats, *b.parameters()])
    for x, y in zip(ga, gb):
        torch.testing.assert_close(x, y, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(a.norm.running_mean, b.norm.running_mean)


@pytest.mark.parametrize("bias", [True, False])
def test_eval_batch_norm_folded_into_the_linear_layer_matches_the_unfolded_layers(generator, bias):
    """In eval mode LinearBNAct folds the batch norm's running statistics into the linear layer; the result
    equals Linear -> BatchNorm1d (eval) -> ReLU computed separately, for forward and forward_grouped."""
    from vmfcontact.nn.encoders.base import LinearBNAct
    from vmfcontact.ops import gather_points

    layer = LinearBNAct(3 + 8, 16)
    if bias:
        layer.linear.bias = torch.nn.Parameter(torch.randn(16, generator=generator))
    with torch.no_grad():  # running statistics and affine parameters far from their init
        layer.norm.running_mean.copy_(torch.randn(16, generator=generator))
        layer.norm.running_var.copy_(torch.rand(16, generator=generator) * 3 + 0.1)
        layer.norm.weight.copy_(torch.randn(16, generator=generator))
        layer.norm.bias.copy_(torch.randn(16, generator=generator))
    layer.eval()

    def reference(x):
        y = torch.nn.functional.linear(x.reshape(-1, x.shape[-1]), layer.linear.weight, layer.linear.bias)
        y = torch.nn.functional.batch_norm(
            y,
            layer.norm.running_mean,
            layer.norm.running_var,
            layer.norm.weight,
            layer.norm.bias,
            training=False,
            eps=layer.norm.eps,
        )
        return torch.relu(y).reshape(*x.shape[:-1], 16)

    x = torch.randn(2, 30, 11, generator=generator)
    torch.testing.assert_close(layer(x), reference(x), rtol=1e-5, atol=1e-5)
    feats = torch.randn(2, 50, 8, generator=generator)
    index = torch.randint(0, 50, (2, 20, 6), generator=generator)
    dp = torch.randn(2, 20, 6, 3, generator=generator)
    want = reference(torch.cat([dp, gather_points(feats, index)], -1))
    torch.testing.assert_close(layer.forward_grouped(dp, feats, index), want, rtol=1e-5, atol=1e-5)
    assert float(want.abs().max()) > 0.1
    assert float((want == 0).float().mean()) > 0.1  # ReLU active both ways
    layer.train()  # training mode: batch statistics, not the folded running ones
    assert not torch.allclose(layer(x), reference(x), atol=1e-3)
