"""D-LinkNet34 / LinkNet34 / lite: architecture, parameter count, reference state-dict layout."""

from __future__ import annotations

from collections import OrderedDict

import pytest
import torch

from geofire.errors import ConfigError, InputDataError
from geofire.roads.networks import (
    ARCHS,
    DLinkNet,
    LinkNet,
    build_model,
    count_parameters,
    expand_input_channels,
    load_state_dict_compat,
)


def _reference_dinknet34_layout(num_channels: int = 3, dblock: bool = True, linknet_head: bool = False) -> OrderedDict:
    """Keys and shapes of the DeepGlobe reference DinkNet34 (networks/dinknet.py), built here
    from the paper/torchvision layout independently of geofire's modules, with the
    ``module.`` prefix of nn.DataParallel and without ``num_batches_tracked`` (PyTorch 0.x)."""
    sd: OrderedDict[str, torch.Tensor] = OrderedDict()
    g = torch.Generator().manual_seed(0)

    def conv(name, cout, cin, k, bias=False):
        sd[f"module.{name}.weight"] = torch.randn(cout, cin, k, k, generator=g) * 0.05
        if bias:
            sd[f"module.{name}.bias"] = torch.randn(cout, generator=g) * 0.05

    def deconv(name, cin, cout, k):
        sd[f"module.{name}.weight"] = torch.randn(cin, cout, k, k, generator=g) * 0.05
        sd[f"module.{name}.bias"] = torch.randn(cout, generator=g) * 0.05

    def bn(name, c):
        sd[f"module.{name}.weight"] = 1 + 0.1 * torch.randn(c, generator=g)
        sd[f"module.{name}.bias"] = 0.1 * torch.randn(c, generator=g)
        sd[f"module.{name}.running_mean"] = 0.1 * torch.randn(c, generator=g)
        sd[f"module.{name}.running_var"] = 1 + 0.1 * torch.rand(c, generator=g)

    conv("firstconv", 64, num_channels, 7)
    bn("firstbn", 64)
    inp = 64
    for li, (planes, blocks) in enumerate(zip((64, 128, 256, 512), (3, 4, 6, 3), strict=True), start=1):
        for b in range(blocks):
            p = f"encoder{li}.{b}"
            cin = inp if b == 0 else planes
            conv(f"{p}.conv1", planes, cin, 3)
            bn(f"{p}.bn1", planes)
            conv(f"{p}.conv2", planes, planes, 3)
            bn(f"{p}.bn2", planes)
            if b == 0 and li > 1:
                conv(f"{p}.downsample.0", planes, cin, 1)
                bn(f"{p}.downsample.1", planes)
        inp = planes
    if dblock:
        for i in range(1, 5):
            conv(f"dblock.dilate{i}", 512, 512, 3, bias=True)
    for name, cin, nf in (("decoder4", 512, 256), ("decoder3", 256, 128), ("decoder2", 128, 64), ("decoder1", 64, 64)):
        conv(f"{name}.conv1", cin // 4, cin, 1, bias=True)
        bn(f"{name}.norm1", cin // 4)
        deconv(f"{name}.deconv2", cin // 4, cin // 4, 3)
        bn(f"{name}.norm2", cin // 4)
        conv(f"{name}.conv3", nf, cin // 4, 1, bias=True)
        bn(f"{name}.norm3", nf)
    deconv("finaldeconv1", 64, 32, 3 if linknet_head else 4)
    conv("finalconv2", 32, 32, 3, bias=True)
    conv("finalconv3", 1, 32, 2 if linknet_head else 3, bias=True)
    return sd


def test_dlinknet34_parameter_count_matches_reference():
    # the reference DinkNet34 has 31,096,129 parameters for 3 input bands (sum over the layout)
    ref = sum(v.numel() for k, v in _reference_dinknet34_layout().items() if "running" not in k)
    assert ref == 31_096_129
    assert count_parameters(build_model("dlinknet34")) == ref
    ref_ln = sum(v.numel() for k, v in _reference_dinknet34_layout(dblock=False, linknet_head=True).items()
                 if "running" not in k)
    assert count_parameters(build_model("linknet34")) == ref_ln


@pytest.mark.parametrize("arch", sorted(ARCHS))
def test_forward_shapes(arch):
    m = build_model(arch).eval()
    with torch.no_grad():
        y = m(torch.randn(2, 3, 64, 96))
    assert y.shape == (2, 1, 64, 96)


def test_loads_reference_state_dict_with_module_prefix():
    sd = _reference_dinknet34_layout()
    m = load_state_dict_compat(DLinkNet(3), sd)
    own = m.state_dict()
    for k, v in sd.items():
        assert torch.equal(own[k[len("module."):]], v)
    # and a linknet layout into LinkNet
    sd2 = _reference_dinknet34_layout(dblock=False, linknet_head=True)
    load_state_dict_compat(LinkNet(3), sd2)


def test_reference_forward_semantics():
    """Dblock = identity + four cascaded dilated conv outputs (paper Fig. 2)."""
    m = DLinkNet(3).eval()
    x = torch.randn(1, 512, 8, 8)
    d = m.dblock
    with torch.no_grad():
        a1 = torch.relu(d.dilate1(x))
        a2 = torch.relu(d.dilate2(a1))
        a3 = torch.relu(d.dilate3(a2))
        a4 = torch.relu(d.dilate4(a3))
        assert torch.allclose(d(x), x + a1 + a2 + a3 + a4)
    assert ([d.dilate1.dilation, d.dilate2.dilation, d.dilate3.dilation, d.dilate4.dilation]
            == [(1, 1), (2, 2), (4, 4), (8, 8)])


def test_rgb_checkpoint_into_rgbnir_model():
    sd = _reference_dinknet34_layout(3)
    m4 = load_state_dict_compat(DLinkNet(4), sd)
    w3 = sd["module.firstconv.weight"]
    w4 = m4.state_dict()["firstconv.weight"]
    assert w4.shape == (64, 4, 7, 7)
    # a grey pixel (all bands equal) gives the same first-conv response as before
    grey3 = torch.ones(1, 3, 7, 7)
    grey4 = torch.ones(1, 4, 7, 7)
    r3 = torch.nn.functional.conv2d(grey3, w3)
    r4 = torch.nn.functional.conv2d(grey4, w4)
    assert torch.allclose(r3, r4, atol=1e-5)
    assert torch.allclose(expand_input_channels(w3, 3), w3)


def test_bad_checkpoints_and_names():
    with pytest.raises(ConfigError, match="unknown road model"):
        build_model("unet")
    sd = _reference_dinknet34_layout()
    with pytest.raises(InputDataError, match="does not fit"):
        load_state_dict_compat(LinkNet(3), sd)  # dblock keys unexpected


def test_lite_is_small():
    m = build_model("dlinknet18_lite")
    assert count_parameters(m) < 2_000_000  # < 8 MB float32: fits the 25 MB package budget


class _Payload:
    """Unpickling this runs code (what a hostile checkpoint would do): it makes a folder."""

    def __init__(self, marker: str):
        self.marker = marker

    def __reduce__(self):
        import os

        return (os.mkdir, (self.marker,))


def test_a_checkpoint_that_would_run_code_is_refused(tmp_path):
    import torch

    from geofire.errors import InputDataError
    from geofire.roads.checkpoints import read_checkpoint

    marker = tmp_path / "the-payload-ran"
    bad = tmp_path / "evil.pt"
    torch.save({"format": "geofire-roads-1", "state_dict": {}, "extra": _Payload(str(marker))}, bad)
    assert not marker.exists()
    with pytest.raises(InputDataError, match="refused: the checkpoint holds Python objects"):
        read_checkpoint(bad)
    assert not marker.exists()
