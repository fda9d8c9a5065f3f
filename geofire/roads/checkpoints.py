"""Loading road segmenters: the bundled weights, a user checkpoint, or the classical extractor.

Checkpoints understood by :func:`read_checkpoint`:

* geofire checkpoints (``torch.save`` of ``{"format": "geofire-roads-1", "arch", "in_channels",
  "depth", "base_width", "state_dict", ...}``), e.g. ``best.pt`` from ``geofire roads train``;
* a bare state dict in the DeepGlobe reference layout, e.g. the official D-LinkNet34 checkpoint
  ``log01_dink34.th`` (keys prefixed ``module.``); the architecture is inferred from the keys
  (``dblock.*`` present -> D-LinkNet, else LinkNet; ResNet depth from the encoder block count;
  input bands from ``firstconv.weight``).
"""

from __future__ import annotations

import logging
import os
import pickle
from importlib import resources
from pathlib import Path
from typing import Any

from geofire.errors import ConfigError, InputDataError

__all__ = ["BUNDLED_WEIGHTS", "BUNDLED_MODELS", "bundled_weights_path", "is_bundled", "read_checkpoint", "load_model",
           "load_predictor"]

log = logging.getLogger(__name__)

#: File name of the general bundled model (RGB) inside ``geofire/roads/weights/``.
BUNDLED_WEIGHTS = "dlinknet18_lite_rgb.pt"

#: Model names a workflow may give instead of a path -> file in ``geofire/roads/weights/``:
#: ``bundled`` (RGB; synthetic scenes + SpaceNet Vegas + generator UAV windows) and
#: ``bundled-uav`` (R, G, B, NIR UAV orthos at ~0.5 m; generator UAV windows only).
BUNDLED_MODELS = {"bundled": BUNDLED_WEIGHTS, "bundled-uav": "dlinknet18_lite_rgbn_uav.pt"}


def is_bundled(spec: str | os.PathLike[str]) -> bool:
    return str(spec) in BUNDLED_MODELS


def bundled_weights_path(name: str = "bundled") -> Path:
    if name not in BUNDLED_MODELS:
        raise ConfigError(f"unknown bundled road model {name!r}; choose one of {sorted(BUNDLED_MODELS)}")
    p = Path(str(resources.files("geofire.roads") / "weights" / BUNDLED_MODELS[name]))
    if not p.exists():
        raise InputDataError(
            f"the bundled road model {p} is missing from this installation; reinstall geofire or "
            "give a checkpoint path (model: /path/to/best.pt) or model: classical")
    return p


def read_checkpoint(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a checkpoint into ``{"arch", "in_channels", "depth", "base_width", "state_dict", ...}``."""
    import torch

    p = Path(path)
    if not p.exists():
        raise InputDataError(f"{p}: checkpoint not found")
    try:
        # weights only: a checkpoint is data; unpickling arbitrary objects would run their code
        ck = torch.load(p, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        raise InputDataError(
            f"{p}: refused: the checkpoint holds Python objects besides tensors and plain values, and "
            "loading them would run code from the file. Save only the weights "
            "(torch.save(model.state_dict(), path)) or a geofire checkpoint (geofire roads train)") from exc
    except Exception as exc:
        raise InputDataError(f"{p}: not a PyTorch checkpoint ({exc})") from exc
    if not isinstance(ck, dict):
        raise InputDataError(f"{p}: expected a state dict or a geofire checkpoint, got {type(ck).__name__}")
    if ck.get("format", "").startswith("geofire-roads"):
        ck = dict(ck)
        ck["state_dict"] = {k: (v.float() if v.is_floating_point() else v) for k, v in ck["state_dict"].items()}
        return ck
    sd = ck.get("state_dict", ck)
    keys = [k[7:] if k.startswith("module.") else k for k in sd]
    if "firstconv.weight" not in keys:
        raise InputDataError(f"{p}: no 'firstconv.weight' key: not a D-LinkNet/LinkNet checkpoint")
    w = sd.get("firstconv.weight", sd.get("module.firstconv.weight"))
    n_blocks = {int(k.split(".")[1]) for k in keys if k.startswith("encoder3.")}
    depth = 34 if len(n_blocks) == 6 else 18
    arch = "dlinknet" if any(k.startswith("dblock.") for k in keys) else "linknet"
    return {"arch": arch, "in_channels": int(w.shape[1]), "depth": depth, "base_width": int(w.shape[0]),
            "state_dict": sd, "format": "reference"}


def load_model(spec: str | os.PathLike[str] = "bundled", *, in_channels: int | None = None,
               device: str = "cpu") -> Any:
    """A ready (eval-mode) torch model from a bundled model name (:data:`BUNDLED_MODELS`) or a
    checkpoint path.

    ``in_channels``: use a different number of input bands than the checkpoint was trained
    with (e.g. 4 for RGB+NIR from an RGB checkpoint: the first conv is expanded with
    :func:`geofire.roads.networks.expand_input_channels`).
    """
    from geofire.roads.networks import DLinkNet, LinkNet, load_state_dict_compat

    path = bundled_weights_path(str(spec)) if is_bundled(spec) else Path(spec)
    ck = read_checkpoint(path)
    arch = ck["arch"]
    cls = DLinkNet if arch.startswith("dlinknet") else LinkNet if arch.startswith("linknet") else None
    if cls is None:
        raise ConfigError(f"{path}: unknown architecture {arch!r}")
    model = cls(in_channels or ck["in_channels"], depth=ck["depth"], base_width=ck["base_width"])
    load_state_dict_compat(model, ck["state_dict"])
    model.eval().to(device)
    setattr(model, "checkpoint_info", {k: v for k, v in ck.items() if k != "state_dict"})  # noqa: B010
    return model


def load_predictor(spec: str | os.PathLike[str] = "bundled", *, in_channels: int | None = None,
                   device: str = "auto", tta: bool = False, batch_size: int = 4,
                   threads: int | None = None) -> Any:
    """A per-tile predictor for :func:`geofire.roads.infer.predict_raster`."""
    import torch

    from geofire.roads.infer import TorchPredictor

    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    if threads:
        torch.set_num_threads(int(threads))
    model = load_model(spec, in_channels=in_channels, device=device)
    return TorchPredictor(model, device=device, tta=tta, batch_size=batch_size)
