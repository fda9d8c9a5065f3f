"""Burned-area methods x real scenes: F1, IoU, precision, recall against the reference, over
the observed pixels and over all pixels (unobserved counted as unburned), and how many
pixels were unobserved; the fixed-threshold baselines beside (plain threshold + 1 ha MMU,
no guards, as a user would apply them).

Scenes (``tests/data/sentinel2``, see its CREDITS.md):

* BC C50929 post-fire B12/B11/B9 vs the BC Wildfire Service perimeter; and the same with
  B11 dropped and B9 (945 nm) standing in for the NIR band: the NIR + SWIR2 two-band case;
* Slovenia, 5 real L1C dates without fire, as single images and as the 20 ordered pre/post
  pairs (reference: nothing burned; the count of burned pixels is the score);
* a snowy scene built from a real Slovenia date (snow spectrum mixed in, documented in
  CREDITS.md), with all bands and with only NIR + B11 + B12, NIR + B12, B11 + B12.

Held-out: the ``adaptive`` fit is also made on one half of a scene (columns) and scored on
the other half only (both ways, pixel-weighted): ``adaptive (held-out half)``.

Run: ``python benchmarks/eval_burned_area.py [--markdown]``.
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import rasterio

from geofire.fire import burned, indices
from geofire.fire.validation import score_codes
from geofire.grid import GeoGrid
from geofire.sentinel2.readers import open_source
from geofire.sentinel2.stack import read_scene

DATA = Path(__file__).resolve().parents[1] / "tests" / "data" / "sentinel2"
Bands = dict[str, np.ndarray]


def _read(path: Path) -> tuple[Bands, float]:
    src = open_source(path)
    grid = GeoGrid.from_file(src.path)
    return dict(read_scene(src, grid).bands), float(grid.res[0] * grid.res[1])


def _plain(idx: np.ndarray, thr: float, side: str, min_px: int) -> np.ndarray:
    """A fixed-threshold baseline: threshold + MMU cleaning, no guards."""
    valid = np.isfinite(idx)
    with np.errstate(invalid="ignore"):
        raw = (idx >= thr) if side == "ge" else (idx < thr)
    return burned.finalize(raw & valid, valid, min_pixels=min_px)


def _baselines(post: Bands, pre: Bands | None, nir: str) -> dict[str, Callable[[int], np.ndarray]]:
    out: dict[str, Callable[[int], np.ndarray]] = {}
    has_nir = nir in post and "B12" in post
    if has_nir:
        nb = indices.nbr(post, nir)
        out["NBR < 0.1"] = lambda k: _plain(nb, 0.10, "lt", k)
        out["NBR < 0"] = lambda k: _plain(nb, 0.0, "lt", k)
    if "B11" in post and "B12" in post:
        n2 = indices.nbr2(post)
        out["NBR2 < 0"] = lambda k: _plain(n2, 0.0, "lt", k)
    if pre is not None and has_nir and nir in pre:
        d = indices.dnbr(indices.nbr(pre, nir), indices.nbr(post, nir))
        out["dNBR >= 0.1"] = lambda k: _plain(d, 0.10, "ge", k)
    return out


def _methods(post: Bands, pre: Bands | None, nir: str) -> dict[str, Callable[[int], np.ndarray]]:
    out: dict[str, Callable[[int], np.ndarray]] = {}
    for m in ("adaptive", "dnbr"):
        try:
            burned.choose_method(set(post), set(pre) if pre is not None else None, m, nir)
        except Exception:
            continue

        def run(k: int, m: str = m) -> np.ndarray:
            return burned.burned_area(post, pre=pre if m == "dnbr" else None, method=m, nir=nir,
                                      pixel_area_m2=1.0, mmu_m2=float(k)).codes
        out[m] = run
    return out


def _held_out(post: Bands, nir: str, ref: np.ndarray, min_px: int) -> dict[str, Any]:
    """adaptive fitted on one column half, scored on the other (both ways, summed counts)."""
    w = ref.shape[1] // 2
    halves = [(slice(None), slice(0, w)), (slice(None), slice(w, None))]
    tp = fp = fn = 0
    for fit_h, test_h in (halves, halves[::-1]):
        sub_fit = {k: v[fit_h] for k, v in post.items()}
        sub_test = {k: v[test_h] for k, v in post.items()}
        f = burned.fit([burned.sample_for_fit(sub_fit, method="adaptive", nir=nir)], "adaptive")
        blk = burned.classify(sub_test, method="adaptive", fit=f, nir=nir)
        codes = burned.finalize(blk.raw, blk.valid, min_pixels=min_px)
        s = score_codes(codes, ref[test_h])
        tp, fp, fn = tp + int(s["tp"]), fp + int(s["fp"]), fn + int(s["fn"])
    return {"f1": round(2 * tp / max(1, 2 * tp + fp + fn), 4), "iou": round(tp / max(1, tp + fp + fn), 4),
            "precision": round(tp / max(1, tp + fp), 4), "recall": round(tp / max(1, tp + fn), 4)}


def evaluate() -> list[dict[str, Any]]:
    """Every method and baseline on every real scene (rows of plain values)."""
    rows: list[dict[str, Any]] = []
    bc, px_area = _read(DATA / "bc-C50929-burn-scar" / "C50929_mrap_prepost.bin")
    with rasterio.open(DATA / "bc-C50929-burn-scar" / "DERIVED_C50929_bcws_perimeter.tif") as ds:
        ref = ds.read(1) == 1
    min_px = max(1, int(round(10000.0 / px_area)))
    two_band = {"B08": bc["B09"], "B12": bc["B12"]}
    for scene, post, nir in (("BC C50929 (B12, B11, B9)", bc, "B8A"),
                             ("BC C50929 (B9 as NIR + B12 only)", two_band, "B08")):
        for name, fn in {**_methods(post, None, nir), **_baselines(post, None, nir)}.items():
            rows.append({"scene": scene, "method": name, **score_codes(fn(min_px), ref)})
        rows.append({"scene": scene, "method": "adaptive (held-out half)", **_held_out(post, nir, ref, min_px)})
    # negative controls: nothing burned
    slo = [_read(f)[0] for f in sorted((DATA / "slovenia-L1C-no-fire").glob("DERIVED_slovenia_L1C_scene*.tif"))]
    snow, _ = _read(DATA / "slovenia-snow-DERIVED" / "DERIVED_slovenia_L1C_scene2_snow.tif")
    controls: list[tuple[str, Bands, Bands | None, str]] = []
    controls += [(f"Slovenia date {i} (13 bands)", b, None, "B8A") for i, b in enumerate(slo)]
    controls += [(f"Slovenia pair {i}->{j}", slo[j], slo[i], "B8A") for i in range(5) for j in range(5) if i != j]
    controls += [("snow (13 bands)", snow, None, "B8A"), ("snow -> clear pair", slo[2], snow, "B8A"),
                 ("clear -> snow pair", snow, slo[2], "B8A")]
    controls += [(f"snow ({'+'.join(k)})", {b: snow[b] for b in k}, None, "B8A")
                 for k in (("B8A", "B11", "B12"), ("B8A", "B12"), ("B11", "B12"))]
    for scene, post, pre, nir in controls:
        no_fire = np.zeros(next(iter(post.values())).shape, dtype=bool)
        for name, fn in {**_methods(post, pre, nir), **_baselines(post, pre, nir)}.items():
            codes = fn(100)  # 1 ha at the 10 m grid
            rows.append({"scene": scene, "method": name, "burned_px": int((codes == 1).sum()),
                         "n_unobserved": int((codes == 255).sum()), "n_pixels": int(codes.size),
                         **{k: v for k, v in score_codes(codes, no_fire).items() if k in ("fp",)}})
    return rows


def _fmt(v: Any) -> str:
    return "-" if v is None or (isinstance(v, float) and not np.isfinite(v)) else str(v)


def print_tables(rows: list[dict[str, Any]]) -> None:
    """Two markdown tables: scored scenes, and the no-fire controls summarised per method."""
    print("| scene | method | F1 | IoU | precision | recall | F1 all px | unobserved px |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        if "f1" not in r:
            continue
        allp = r.get("all_pixels", {})
        print(f"| {r['scene']} | {r['method']} | {_fmt(r['f1'])} | {_fmt(r['iou'])} | {_fmt(r['precision'])} | "
              f"{_fmt(r['recall'])} | {_fmt(allp.get('f1'))} | {_fmt(r.get('n_unobserved'))} |")
    print()
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in rows:
        if "burned_px" in r:
            sc = r["scene"]
            grp = "Slovenia pairs" if sc.startswith("Slovenia pair") else \
                "Slovenia dates" if sc.startswith("Slovenia date") else sc
            groups.setdefault((grp, r["method"]), []).append(r)
    print("| no-fire scenes | method | scenes | burned px (sum) | worst scene | unobserved px (sum) |")
    print("|---|---|---|---|---|---|")
    for (grp, m), rs in groups.items():
        worst = max(rs, key=lambda r: r["burned_px"])
        print(f"| {grp} | {m} | {len(rs)} | {sum(r['burned_px'] for r in rs)} | "
              f"{worst['scene'] if worst['burned_px'] else '-'} | {sum(r['n_unobserved'] for r in rs)} |")


def main() -> None:
    """Print the methods x scenes tables."""
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()
    logging.basicConfig(level=logging.WARNING)
    print_tables(evaluate())


if __name__ == "__main__":
    main()
