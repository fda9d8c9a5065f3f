"""An offline web map of a run folder: ``map.html`` with its assets in ``web/``.

Opened from the run folder in any browser, with no network: Leaflet 1.9.4 (BSD-2-Clause,
vendored from the npm package ``leaflet`` in ``geofire/export/web/leaflet/``) is copied into
``web/``, the data go into ``web/data.js`` (a script, not a fetched file, so ``file://`` pages
work), and the Sentinel-2 true-colour backdrop into ``web/true_colour.png``, warped to Web
Mercator so Leaflet places it exactly. The page shows the fire isochrones with a time slider
(everything the fire reaches by the chosen time), escape routes with ETA / slack popups,
people to evacuate (those without a safe route ringed in red), shelters, trigger points and
the roads; a layer switcher, a scale bar, and the SYNTHETIC banner where the inputs are.
"""

from __future__ import annotations

import html
import json
import logging
import shutil
from collections.abc import Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from geofire import layers as L
from geofire.grid import atomic_output

__all__ = ["write_web_map", "WEB_LAYERS", "WEB_DIR", "LEAFLET_DIR"]

log = logging.getLogger(__name__)

#: The page's files: ``map.html`` (template), ``geofire-map.js`` (the page's script) and the
#: vendored Leaflet in ``leaflet/`` (leaflet.js, leaflet.css, images/, LICENSE).
WEB_DIR = Path(__file__).with_name("web")
LEAFLET_DIR = WEB_DIR / "leaflet"
#: Layers the page shows, bottom first, with the properties it keeps.
WEB_LAYERS: dict[str, tuple[str, ...]] = {
    L.ROAD_EDGES: ("name", "condition", "highway"),
    L.FIRE_ISOCHRONES: ("minutes", "valid_at"),
    L.ROUTES: ("route_id", "start_id", "shelter_id", "rank", "mode", "depart", "eta", "travel_time_s", "length_m",
               "min_slack_s", "eta_label"),
    L.TRIGGER_POINTS: ("status", "latest_departure", "advice"),
    L.SHELTERS: ("shelter_id", "name", "best_for", "blocked"),
    L.EVACUEES: ("start_id", "name", "status", "depart", "latest_safe_departure", "message", "advice"),
    L.EVACUATION_ZONES: ("zone_id", "name", "order", "warn_at", "plan", "persons", "vehicles", "caught_persons",
                         "clearance_s"),
}
#: Trigger points worth a marker (the others only say the fire never comes).
_TRIGGER_SHOWN = ("leave before", "cut off by fire", "no safe departure")
_MAX_OVERLAY_PX = 2048


def write_web_map(run_dir: str | Path, layers: Mapping[str, Any], *, title: str, synthetic: bool,
                  reference_time: datetime, s2_stack: Path | None = None) -> dict[str, Path]:
    """Write ``map.html`` and ``web/`` into a run folder.

    Parameters
    ----------
    run_dir : str or Path
        The run folder.
    layers : mapping of str to GeoDataFrame
        The prepared vector layers (:func:`geofire.export.gpkg.prepare_layers`); those in
        :data:`WEB_LAYERS` are shown.
    title : str
        The page title (the place).
    synthetic : bool
        The inputs are synthetic (a banner says so).
    reference_time : datetime
        The run's reference time (UTC): the time slider's origin.
    s2_stack : Path or None, optional
        The Sentinel-2 stack; its true colour (B04, B03, B02) becomes the backdrop.

    Returns
    -------
    dict of str to Path
        ``web_map`` -> ``map.html``; empty when the vendored Leaflet is missing (logged).
    """
    from geofire.export.geojson import iso_utc, to_rfc7946

    run = Path(run_dir)
    if not all((d / f).exists() for d, f in ((LEAFLET_DIR, "leaflet.js"), (WEB_DIR, "map.html"),
                                                (WEB_DIR, "geofire-map.js"))):
        log.warning("web map not written: its page or the vendored Leaflet is missing from %s", WEB_DIR)
        return {}
    web = run / "web"
    web.mkdir(parents=True, exist_ok=True)
    for src, dst in (("leaflet.js", "leaflet.js"), ("leaflet.css", "leaflet.css"), ("LICENSE", "leaflet-LICENSE.txt")):
        shutil.copyfile(LEAFLET_DIR / src, web / dst)
    (web / "images").mkdir(exist_ok=True)
    for img in sorted((LEAFLET_DIR / "images").glob("*.png")):
        shutil.copyfile(img, web / "images" / img.name)

    data: dict[str, Any] = {"title": title, "synthetic": bool(synthetic), "reference_time": iso_utc(reference_time),
                            "made": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"), "layers": {}}
    for name, keep in WEB_LAYERS.items():
        if name not in layers or not len(layers[name]):
            continue
        g = layers[name]
        if name == L.TRIGGER_POINTS and "status" in g:
            g = g[g["status"].isin(_TRIGGER_SHOWN)]
        cols = [c for c in keep if c in g.columns]
        data["layers"][name] = to_rfc7946(g[[*cols, g.geometry.name]], precision=6, index_ids=True)
    if s2_stack is not None and Path(s2_stack).exists():
        overlay = _true_colour_png(Path(s2_stack), web / "true_colour.png")
        if overlay is not None:
            data["overlay"] = {"href": "web/true_colour.png", "bounds": overlay,
                               "title": "Sentinel-2 true colour (B04, B03, B02)"}
    text = json.dumps(data, ensure_ascii=False, allow_nan=False, separators=(",", ":"))
    with atomic_output(web / "data.js") as tmp:
        tmp.write_text(f"window.GEOFIRE = {text};\n", encoding="utf-8")
    shutil.copyfile(WEB_DIR / "geofire-map.js", web / "geofire-map.js")
    page = run / "map.html"
    with atomic_output(page) as tmp:
        tmp.write_text((WEB_DIR / "map.html").read_text(encoding="utf-8").replace("{{TITLE}}", html.escape(title)),
                       encoding="utf-8")
    return {"web_map": page}


def _true_colour_png(stack: Path, out: Path) -> list[list[float]] | None:
    """B04/B03/B02 of the stack (reflectance 0-0.3 stretched to 0-255, transparent where
    missing) warped to Web Mercator; returns its ``[[south, west], [north, east]]``."""
    import numpy as np
    import rasterio
    from PIL import Image
    from pyproj import Transformer
    from rasterio.warp import Resampling, calculate_default_transform, reproject

    from geofire.grid import open_raster

    with open_raster(stack) as ds:
        names = [(d or "").upper() for d in ds.descriptions]
        if not all(b in names for b in ("B04", "B03", "B02")):
            return None
        idx = [names.index(b) + 1 for b in ("B04", "B03", "B02")]
        dst_crs = rasterio.crs.CRS.from_epsg(3857)
        transform, w, h = calculate_default_transform(ds.crs, dst_crs, ds.width, ds.height, *ds.bounds)
        f = max(1.0, max(w, h) / _MAX_OVERLAY_PX)
        w, h = max(1, int(w / f)), max(1, int(h / f))
        transform = transform * transform.scale(f, f)
        rgb = np.full((3, h, w), np.nan, dtype="float32")
        for k, b in enumerate(idx):
            reproject(ds.read(b).astype("float32"), rgb[k], src_transform=ds.transform, src_crs=ds.crs,
                      dst_transform=transform, dst_crs=dst_crs, resampling=Resampling.bilinear,
                      src_nodata=np.nan, dst_nodata=np.nan)
    valid = np.isfinite(rgb).all(axis=0)
    img = np.clip(np.nan_to_num(rgb) / 0.3 * 255.0, 0, 255).astype("uint8")
    rgba = np.dstack([*img, np.where(valid, 255, 0).astype("uint8")])
    with atomic_output(out) as tmp:
        Image.fromarray(rgba, "RGBA").save(tmp, format="PNG")
    x0, y1 = transform * (0, 0)
    x1, y0 = transform * (w, h)
    to_ll = Transformer.from_crs(3857, 4326, always_xy=True)
    west, south = to_ll.transform(x0, y0)
    east, north = to_ll.transform(x1, y1)
    return [[round(south, 7), round(west, 7)], [round(north, 7), round(east, 7)]]
