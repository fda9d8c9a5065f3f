"""Road extraction metrics: pixel IoU / precision / recall / F1, and APLS (graph similarity).

APLS (Average Path Length Similarity; Van Etten, Lindenbaum & Bacastow, "SpaceNet: A Remote
Sensing Dataset and Challenge Series", arXiv:1807.01232, 2018, and the CosmiQ reference code
github.com/CosmiQ/apls) is implemented in :mod:`geofire.roads.apls`.
"""

from __future__ import annotations

import numpy as np

__all__ = ["confusion", "iou", "f1", "mask_scores"]


def confusion(pred: np.ndarray, truth: np.ndarray, valid: np.ndarray | None = None) -> tuple[int, int, int, int]:
    """(tp, fp, fn, tn) of two boolean masks (``valid`` restricts the pixels counted).

    Parameters
    ----------
    pred
        Predicted road mask (nonzero = road).
    truth
        Reference road mask, same shape.
    valid
        Pixels to count (nonzero = counted); default all.

    Returns
    -------
    tuple of int
        Pixel counts (true positives, false positives, false negatives, true negatives).

    Raises
    ------
    ValueError
        If the mask shapes differ.
    """
    p = np.asarray(pred).astype(bool)
    t = np.asarray(truth).astype(bool)
    if p.shape != t.shape:
        raise ValueError(f"mask shapes differ: {p.shape} vs {t.shape}")
    if valid is not None:
        v = np.asarray(valid).astype(bool)
        p, t = p[v], t[v]
    tp = int(np.count_nonzero(p & t))
    fp = int(np.count_nonzero(p & ~t))
    fn = int(np.count_nonzero(~p & t))
    tn = int(p.size - tp - fp - fn)
    return tp, fp, fn, tn


def iou(pred: np.ndarray, truth: np.ndarray, valid: np.ndarray | None = None) -> float:
    """Intersection over union of the road class; 1.0 when both masks are empty.

    Parameters
    ----------
    pred, truth, valid
        Predicted and reference road masks and the pixels counted, as in :func:`confusion`.

    Returns
    -------
    float
        ``tp / (tp + fp + fn)``, in 0-1.
    """
    tp, fp, fn, _ = confusion(pred, truth, valid)
    d = tp + fp + fn
    return tp / d if d else 1.0


def f1(pred: np.ndarray, truth: np.ndarray, valid: np.ndarray | None = None) -> float:
    """F1 (= Dice) of the road class; 1.0 when both masks are empty.

    Parameters
    ----------
    pred, truth, valid
        Predicted and reference road masks and the pixels counted, as in :func:`confusion`.

    Returns
    -------
    float
        ``2 tp / (2 tp + fp + fn)``, in 0-1.
    """
    tp, fp, fn, _ = confusion(pred, truth, valid)
    d = 2 * tp + fp + fn
    return 2 * tp / d if d else 1.0


def mask_scores(pred: np.ndarray, truth: np.ndarray, valid: np.ndarray | None = None) -> dict[str, float]:
    """Pixel scores of the road class; each is 1.0 when its denominator is 0.

    Parameters
    ----------
    pred, truth, valid
        Predicted and reference road masks and the pixels counted, as in :func:`confusion`.

    Returns
    -------
    dict of str to float
        ``iou``, ``f1``, ``precision`` and ``recall``, each in 0-1.
    """
    tp, fp, fn, tn = confusion(pred, truth, valid)
    return {
        "iou": tp / (tp + fp + fn) if tp + fp + fn else 1.0,
        "f1": 2 * tp / (2 * tp + fp + fn) if 2 * tp + fp + fn else 1.0,
        "precision": tp / (tp + fp) if tp + fp else 1.0,
        "recall": tp / (tp + fn) if tp + fn else 1.0,
    }
