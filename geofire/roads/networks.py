"""D-LinkNet and LinkNet road segmentation networks in plain PyTorch.

D-LinkNet34 (Zhou, Zhang & Wu, "D-LinkNet: LinkNet with Pretrained Encoder and Dilated
Convolution for High Resolution Satellite Imagery Road Extraction", CVPR Workshops 2018,
winner of the DeepGlobe 2018 road challenge) = a ResNet-34 encoder (He et al. 2016), a centre
block of four cascaded 3x3 convolutions with dilation 1, 2, 4, 8 whose outputs are summed with
the identity, LinkNet decoder blocks (Chaurasia & Culurciello 2017: 1x1 conv -> 3x3 transposed
conv stride 2 -> 1x1 conv, each BN + ReLU) with additive skips, and a head of one 4x4
transposed conv (stride 2) and two 3x3 convs.

Module and parameter names follow the reference implementation
(github.com/zlckanata/DeepGlobe-Road-Extraction-Challenge, ``networks/dinknet.py``:
``firstconv``, ``firstbn``, ``encoder1..4`` (torchvision ResNet ``layer1..4`` layout),
``dblock.dilate1..4``, ``decoder4..1``, ``finaldeconv1``, ``finalconv2``, ``finalconv3``), so the
official DeepGlobe checkpoint (``log01_dink34.th``, saved from ``nn.DataParallel``, keys
prefixed ``module.``) loads with :func:`load_state_dict_compat`. torchvision is not needed: the
ResNet encoder is written here with torchvision's key names.

Differences from the reference, on purpose: ``forward`` returns *logits* (the reference applies
a sigmoid; use :func:`torch.sigmoid`), so training can use the numerically stable
BCE-with-logits loss.
"""

from __future__ import annotations

import logging
from collections import OrderedDict
from collections.abc import Mapping
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

__all__ = [
    "DLinkNet",
    "LinkNet",
    "ARCHS",
    "build_model",
    "count_parameters",
    "load_state_dict_compat",
    "expand_input_channels",
]

log = logging.getLogger(__name__)


# ---- ResNet (torchvision key layout) --------------------------------------------------------


class BasicBlock(nn.Module):
    """ResNet basic block (two 3x3 convs), torchvision names: conv1, bn1, relu, conv2, bn2,
    downsample (Sequential(conv 1x1, bn))."""

    expansion = 1

    def __init__(self, inplanes: int, planes: int, stride: int = 1, downsample: nn.Module | None = None):
        super().__init__()
        self.conv1 = nn.Conv2d(inplanes, planes, 3, stride=stride, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = nn.Conv2d(planes, planes, 3, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.downsample = downsample

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        if self.downsample is not None:
            identity = self.downsample(x)
        return self.relu(out + identity)


def _make_layer(inplanes: int, planes: int, blocks: int, stride: int) -> nn.Sequential:
    downsample = None
    if stride != 1 or inplanes != planes:
        downsample = nn.Sequential(
            nn.Conv2d(inplanes, planes, 1, stride=stride, bias=False), nn.BatchNorm2d(planes)
        )
    layers = [BasicBlock(inplanes, planes, stride, downsample)]
    layers += [BasicBlock(planes, planes) for _ in range(1, blocks)]
    return nn.Sequential(*layers)


_RESNET_BLOCKS = {18: (2, 2, 2, 2), 34: (3, 4, 6, 3)}


def _init_resnet(modules: Any) -> None:
    # torchvision's ResNet initialisation (He normal, fan_out; BN weight 1, bias 0)
    for m in modules:
        if isinstance(m, nn.Conv2d):
            nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
        elif isinstance(m, nn.BatchNorm2d):
            nn.init.constant_(m.weight, 1)
            nn.init.constant_(m.bias, 0)


# ---- D-LinkNet pieces (reference names) -----------------------------------------------------


class Dblock(nn.Module):
    """D-LinkNet centre: cascaded dilated 3x3 convs (dilation 1, 2, 4, 8), each followed by
    ReLU; output = input + the four intermediate outputs (Zhou et al. 2018, Fig. 2)."""

    def __init__(self, channel: int):
        super().__init__()
        self.dilate1 = nn.Conv2d(channel, channel, 3, dilation=1, padding=1)
        self.dilate2 = nn.Conv2d(channel, channel, 3, dilation=2, padding=2)
        self.dilate3 = nn.Conv2d(channel, channel, 3, dilation=4, padding=4)
        self.dilate4 = nn.Conv2d(channel, channel, 3, dilation=8, padding=8)
        for m in self.modules():
            if isinstance(m, nn.Conv2d) and m.bias is not None:
                m.bias.data.zero_()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        d1 = F.relu(self.dilate1(x))
        d2 = F.relu(self.dilate2(d1))
        d3 = F.relu(self.dilate3(d2))
        d4 = F.relu(self.dilate4(d3))
        return x + d1 + d2 + d3 + d4


class DecoderBlock(nn.Module):
    """LinkNet decoder block: 1x1 conv (C -> C/4), 3x3 transposed conv stride 2, 1x1 conv
    (C/4 -> n_filters), each with BN + ReLU."""

    def __init__(self, in_channels: int, n_filters: int):
        super().__init__()
        mid = in_channels // 4
        self.conv1 = nn.Conv2d(in_channels, mid, 1)
        self.norm1 = nn.BatchNorm2d(mid)
        self.deconv2 = nn.ConvTranspose2d(mid, mid, 3, stride=2, padding=1, output_padding=1)
        self.norm2 = nn.BatchNorm2d(mid)
        self.conv3 = nn.Conv2d(mid, n_filters, 1)
        self.norm3 = nn.BatchNorm2d(n_filters)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = F.relu(self.norm1(self.conv1(x)))
        x = F.relu(self.norm2(self.deconv2(x)))
        return F.relu(self.norm3(self.conv3(x)))


class _LinkNetBase(nn.Module):
    """ResNet encoder + LinkNet decoder; subclasses choose centre block and head."""

    arch = "base"

    def __init__(self, in_channels: int = 3, num_classes: int = 1, *, depth: int = 34, base_width: int = 64):
        super().__init__()
        if depth not in _RESNET_BLOCKS:
            raise ValueError(f"encoder depth must be one of {sorted(_RESNET_BLOCKS)}, got {depth}")
        if in_channels < 1:
            raise ValueError(f"in_channels must be >= 1, got {in_channels}")
        w = base_width
        filters = [w, 2 * w, 4 * w, 8 * w]
        self.in_channels = in_channels
        self.depth = depth
        self.base_width = base_width
        blocks = _RESNET_BLOCKS[depth]
        self.firstconv = nn.Conv2d(in_channels, w, 7, stride=2, padding=3, bias=False)
        self.firstbn = nn.BatchNorm2d(w)
        self.firstrelu = nn.ReLU(inplace=True)
        self.firstmaxpool = nn.MaxPool2d(3, stride=2, padding=1)
        self.encoder1 = _make_layer(w, filters[0], blocks[0], 1)
        self.encoder2 = _make_layer(filters[0], filters[1], blocks[1], 2)
        self.encoder3 = _make_layer(filters[1], filters[2], blocks[2], 2)
        self.encoder4 = _make_layer(filters[2], filters[3], blocks[3], 2)
        _init_resnet(self.modules())
        self.decoder4 = DecoderBlock(filters[3], filters[2])
        self.decoder3 = DecoderBlock(filters[2], filters[1])
        self.decoder2 = DecoderBlock(filters[1], filters[0])
        self.decoder1 = DecoderBlock(filters[0], filters[0])
        self._filters = filters

    def config(self) -> dict[str, Any]:
        return {"arch": self.arch, "in_channels": self.in_channels, "depth": self.depth,
                "base_width": self.base_width}

    def _encode(self, x: torch.Tensor) -> tuple[torch.Tensor, ...]:
        x = self.firstmaxpool(self.firstrelu(self.firstbn(self.firstconv(x))))
        e1 = self.encoder1(x)
        e2 = self.encoder2(e1)
        e3 = self.encoder3(e2)
        e4 = self.encoder4(e3)
        return e1, e2, e3, e4

    def _decode(self, e1: torch.Tensor, e2: torch.Tensor, e3: torch.Tensor, e4: torch.Tensor) -> torch.Tensor:
        d4 = self.decoder4(e4) + e3
        d3 = self.decoder3(d4) + e2
        d2 = self.decoder2(d3) + e1
        return self.decoder1(d2)


class DLinkNet(_LinkNetBase):
    """D-LinkNet (``depth`` 34 and ``base_width`` 64: D-LinkNet34 of the paper, 31.1 M
    parameters for 3 input bands). Input (N, C, H, W) with H, W multiples of 32; output
    logits (N, num_classes, H, W)."""

    arch = "dlinknet"

    def __init__(self, in_channels: int = 3, num_classes: int = 1, *, depth: int = 34, base_width: int = 64):
        super().__init__(in_channels, num_classes, depth=depth, base_width=base_width)
        f0 = self._filters[0]
        head = max(16, f0 // 2)
        self.dblock = Dblock(self._filters[3])
        self.finaldeconv1 = nn.ConvTranspose2d(f0, head, 4, 2, 1)
        self.finalconv2 = nn.Conv2d(head, head, 3, padding=1)
        self.finalconv3 = nn.Conv2d(head, num_classes, 3, padding=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        e1, e2, e3, e4 = self._encode(x)
        e4 = self.dblock(e4)
        d1 = self._decode(e1, e2, e3, e4)
        out = F.relu(self.finaldeconv1(d1))
        out = F.relu(self.finalconv2(out))
        return self.finalconv3(out)


class LinkNet(_LinkNetBase):
    """LinkNet34 baseline as in the reference code (no centre block; head: 3x3 transposed conv
    stride 2 without padding, 3x3 conv, 2x2 conv with padding 1)."""

    arch = "linknet"

    def __init__(self, in_channels: int = 3, num_classes: int = 1, *, depth: int = 34, base_width: int = 64):
        super().__init__(in_channels, num_classes, depth=depth, base_width=base_width)
        f0 = self._filters[0]
        head = max(16, f0 // 2)
        self.finaldeconv1 = nn.ConvTranspose2d(f0, head, 3, stride=2)
        self.finalconv2 = nn.Conv2d(head, head, 3)
        self.finalconv3 = nn.Conv2d(head, num_classes, 2, padding=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        d1 = self._decode(*self._encode(x))
        out = F.relu(self.finaldeconv1(d1))
        out = F.relu(self.finalconv2(out))
        return self.finalconv3(out)


#: Named architectures: name -> (class, depth, base_width).
ARCHS: dict[str, tuple[type[_LinkNetBase], int, int]] = {
    "dlinknet34": (DLinkNet, 34, 64),
    "linknet34": (LinkNet, 34, 64),
    # CPU variant: ResNet-18 layout at a quarter of the width (1/16 of the multiply-adds)
    "dlinknet18_lite": (DLinkNet, 18, 16),
}


def build_model(arch: str = "dlinknet34", in_channels: int = 3, *, num_classes: int = 1,
                depth: int | None = None, base_width: int | None = None) -> _LinkNetBase:
    """Instantiate a named architecture (see :data:`ARCHS`); ``depth``/``base_width``
    override the named defaults (arch may then be the bare ``dlinknet`` / ``linknet``)."""
    from geofire.errors import ConfigError

    if arch in ARCHS:
        cls, d, w = ARCHS[arch]
    elif arch in ("dlinknet", "linknet"):
        cls, d, w = (DLinkNet if arch == "dlinknet" else LinkNet), 34, 64
    else:
        raise ConfigError(f"unknown road model architecture {arch!r}; choose one of {sorted(ARCHS)}")
    return cls(in_channels, num_classes, depth=depth or d, base_width=base_width or w)


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def expand_input_channels(weight: torch.Tensor, in_channels: int) -> torch.Tensor:
    """First-conv weight (out, c, k, k) -> (out, in_channels, k, k) for extra input bands
    (e.g. NIR after RGB): each new channel gets the mean of the existing filters and the whole
    kernel is rescaled by c / in_channels, so a pixel whose bands are all equal gives the same
    response as before (the usual way to reuse an RGB-pretrained stem for RGB+NIR)."""
    c = weight.shape[1]
    if in_channels == c:
        return weight
    if in_channels < c:
        return weight[:, :in_channels] * (c / in_channels)
    extra = weight.mean(dim=1, keepdim=True).repeat(1, in_channels - c, 1, 1)
    return torch.cat([weight, extra], dim=1) * (c / in_channels)


def load_state_dict_compat(model: nn.Module, state: Mapping[str, Any], *, strict: bool = True) -> nn.Module:
    """Load a state dict in the reference layout into ``model``.

    Tolerates: a ``module.`` prefix (``nn.DataParallel`` checkpoints such as the official
    ``log01_dink34.th``), a wrapping ``{"state_dict": ...}``, missing BatchNorm
    ``num_batches_tracked`` buffers (checkpoints from PyTorch < 0.4.1), and a first conv with
    fewer/more input channels than the model (expanded with :func:`expand_input_channels`).
    """
    from geofire.errors import InputDataError

    if "state_dict" in state and isinstance(state["state_dict"], Mapping):
        state = state["state_dict"]
    clean: OrderedDict[str, torch.Tensor] = OrderedDict()
    for k, v in state.items():
        clean[k[len("module."):] if k.startswith("module.") else k] = v
    own = model.state_dict()
    for k, v in own.items():
        if k.endswith("num_batches_tracked") and k not in clean:
            clean[k] = v.clone()
    w = clean.get("firstconv.weight")
    if w is not None and w.shape[1] != own["firstconv.weight"].shape[1]:
        log.info("expanding first conv from %d to %d input bands", w.shape[1], own["firstconv.weight"].shape[1])
        clean["firstconv.weight"] = expand_input_channels(w, own["firstconv.weight"].shape[1])
    if strict:
        missing = sorted(set(own) - set(clean))
        unexpected = sorted(set(clean) - set(own))
        shape_bad = [k for k in own if k in clean and tuple(clean[k].shape) != tuple(own[k].shape)]
        if missing or unexpected or shape_bad:
            raise InputDataError(
                "the checkpoint does not fit the model "
                f"({type(model).__name__} {getattr(model, 'config', lambda: {})()}): "
                f"missing {missing[:5]}{'...' if len(missing) > 5 else ''}, "
                f"unexpected {unexpected[:5]}{'...' if len(unexpected) > 5 else ''}, "
                f"wrong shape {shape_bad[:5]}. Choose the architecture the checkpoint was trained with."
            )
    model.load_state_dict(clean, strict=strict)
    return model
