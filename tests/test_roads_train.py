"""Training loop: loss, data sources, determinism, checkpoints and resume, CLI arguments."""

from __future__ import annotations

import argparse

import cv2
import numpy as np
import pytest
import torch

from geofire.errors import ConfigError, InputDataError
from geofire.roads.checkpoints import load_model, read_checkpoint
from geofire.roads.train import (
    DeepGlobeFolder,
    SyntheticScenes,
    add_train_arguments,
    dice_bce_loss,
    main_train,
    rasterise_lines,
    train,
)


def test_dice_bce_loss_values():
    t = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    perfect = dice_bce_loss(torch.tensor([[50.0, -50.0], [-50.0, 50.0]]), t)
    assert float(perfect) == pytest.approx(0.0, abs=1e-6)
    # logits 0 -> p = 0.5: BCE = ln 2, Dice = (2*1 + 1) / (2 + 2 + 1) = 0.6
    half = dice_bce_loss(torch.zeros(2, 2), t)
    assert float(half) == pytest.approx(np.log(2) + 0.4, abs=1e-6)


def test_deepglobe_folder(tmp_path):
    img = np.full((64, 64, 3), 100, np.uint8)
    img[:, :, 0] = 200  # red channel (RGB order after reading)
    m = np.zeros((64, 64), np.uint8)
    m[30:34, :] = 255
    cv2.imwrite(str(tmp_path / "1_sat.jpg"), img[:, :, ::-1])
    cv2.imwrite(str(tmp_path / "1_mask.png"), m)
    cv2.imwrite(str(tmp_path / "2_sat.jpg"), img)  # no mask: ignored
    items = DeepGlobeFolder(tmp_path).items()
    assert len(items) == 1
    it = items[0]
    assert it.image.shape == (3, 64, 64) and abs(float(it.image[0].mean()) - 200) < 3
    assert it.mask.sum() == 4 * 64
    with pytest.raises(InputDataError):
        DeepGlobeFolder(tmp_path / "nope")


def test_rasterise_lines_width():
    import geopandas as gpd
    from shapely.geometry import LineString

    from geofire.grid import GeoGrid

    g = GeoGrid.from_bounds((0, 0, 100, 100), 1.0, "EPSG:32631")
    lines = gpd.GeoDataFrame({"lanes": [2]}, geometry=[LineString([(0, 50.25), (100, 50.25)])], crs="EPSG:32631")
    m = rasterise_lines(lines, g)  # 2 lanes -> 3.5 m each side
    assert m[:, 50].sum() == 7
    assert rasterise_lines(lines, g, half_width_m=2.0)[:, 50].sum() == 4


def _tiny(out, seed=0, epochs=2, resume=False):
    return train([SyntheticScenes(3, size=96, seed=5)], out, arch="dlinknet18_lite",
                 val_sources=[SyntheticScenes(1, size=96, seed=99)], epochs=epochs, steps_per_epoch=2,
                 batch_size=2, crop=64, seed=seed, threads=1, resume=resume)


def test_training_is_seeded_checkpoints_and_resume(tmp_path):
    a = _tiny(tmp_path / "a")
    b = _tiny(tmp_path / "b")
    sa, sb = read_checkpoint(a.last_path)["state_dict"], read_checkpoint(b.last_path)["state_dict"]
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert [h["epoch"] for h in a.history] == [1, 2] and "val_iou" in a.history[0]
    # resuming a 2-epoch run to 3 epochs = a straight 3-epoch run
    c = _tiny(tmp_path / "a", epochs=3, resume=True)
    d = _tiny(tmp_path / "d", epochs=3)
    sc, sd = read_checkpoint(c.last_path)["state_dict"], read_checkpoint(d.last_path)["state_dict"]
    assert all(torch.allclose(sc[k].float(), sd[k].float()) for k in sc)
    assert len(c.history) == 3
    m = load_model(a.best_path)
    assert m.in_channels == 3 and not m.training


def test_cli_arguments(tmp_path):
    ap = add_train_arguments(argparse.ArgumentParser())
    args = ap.parse_args(["--out", str(tmp_path / "o"), "--synthetic", "2", "--arch", "dlinknet18_lite",
                          "--epochs", "1", "--steps-per-epoch", "1", "--batch-size", "1", "--crop", "64",
                          "--threads", "1"])
    assert main_train(args) == 0
    assert (tmp_path / "o" / "best.pt").exists()
    with pytest.raises(ConfigError, match="no training data"):
        main_train(ap.parse_args(["--out", str(tmp_path / "x")]))
    with pytest.raises(ConfigError, match="pair"):
        main_train(ap.parse_args(["--out", str(tmp_path / "x"), "--image", "a.tif"]))
