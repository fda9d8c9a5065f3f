"""Scores of a binary product against a reference mask (IoU, F1, precision, recall), over the
observed pixels and over all pixels (unobserved counted as negative)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from rasterio.enums import Resampling

from geofire.grid import GeoGrid, open_raster, read_to_grid

__all__ = ["binary_scores", "score_codes", "score_against_reference"]


def binary_scores(pred: np.ndarray, ref: np.ndarray, valid: np.ndarray | None = None) -> dict[str, float | int]:
    """IoU = TP/(TP+FP+FN), F1 = 2TP/(2TP+FP+FN), precision, recall over ``valid`` pixels."""
    p = np.asarray(pred, dtype=bool)
    r = np.asarray(ref, dtype=bool)
    if valid is not None:
        p, r = p[valid], r[valid]
    tp = int(np.count_nonzero(p & r))
    fp = int(np.count_nonzero(p & ~r))
    fn = int(np.count_nonzero(~p & r))

    def div(a: float, b: float) -> float:
        return round(a / b, 4) if b else float("nan")

    return {"iou": div(tp, tp + fp + fn), "f1": div(2 * tp, 2 * tp + fp + fn), "precision": div(tp, tp + fp),
            "recall": div(tp, tp + fn), "tp": tp, "fp": fp, "fn": fn, "n_pixels": int(p.size)}


def score_codes(codes: np.ndarray, ref: np.ndarray, ref_valid: np.ndarray | None = None) -> dict[str, Any]:
    """Scores of a coded product (1 = positive, 255 = unobserved) against a boolean reference,
    both ways: over the observed pixels (the main keys) and over every pixel with the
    unobserved ones counted as negative (``all_pixels``), with how many were unobserved.

    Parameters
    ----------
    codes : ndarray of uint8
        0 negative, 1 positive, 255 unobserved.
    ref : ndarray of bool
        Reference positives.
    ref_valid : ndarray of bool, optional
        Pixels where the reference is defined (default: all).

    Returns
    -------
    dict
        :func:`binary_scores` of the observed pixels plus ``n_unobserved``,
        ``n_unobserved_reference_positive`` and ``all_pixels`` (the scores over every pixel).
    """
    rv = np.ones(codes.shape, dtype=bool) if ref_valid is None else ref_valid
    unobs = (codes == 255) & rv
    out: dict[str, Any] = dict(binary_scores(codes == 1, ref, rv & ~unobs))
    out["n_unobserved"] = int(unobs.sum())
    out["n_unobserved_reference_positive"] = int((unobs & ref).sum())
    out["all_pixels"] = binary_scores(codes == 1, ref, rv)
    return out


def score_against_reference(product_path: str | Path, reference_path: str | Path, *,
                            product: str = "burned_area") -> dict[str, Any]:
    """Score a product raster (1 = positive, 255 = unobserved) against a reference raster
    (> 0.5 = positive), read onto the product's grid with nearest-neighbour resampling."""
    with open_raster(product_path) as ds:  # the product is on its own grid: a plain read
        grid = GeoGrid.from_dataset(ds)
        masked = ds.read(1, masked=True)
    pred = masked.filled(0)
    ref = read_to_grid(reference_path, grid, resampling=Resampling.nearest, dtype="float32")[0]
    valid = np.isfinite(ref) & ~np.ma.getmaskarray(masked)
    codes = np.where(np.ma.getmaskarray(masked), 255, pred).astype("uint8")
    out: dict[str, Any] = {"product": product, "reference": Path(reference_path).name}
    out.update(score_codes(codes, ref > 0.5, valid))
    return out
