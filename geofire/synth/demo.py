"""The deterministic synthetic demo scenario.

``generate_demo(out_dir)`` writes, for a ~4 km x 4.4 km AOI on Jinyun Mountain (Beibei,
Chongqing; the case study of Liu & Sziranyi), in EPSG:32648:

========================  ==================================================================
key                       file (relative to ``out_dir``)
========================  ==================================================================
``aoi``                   ``aoi.geojson`` (lon/lat polygon; same bytes as ``aoi/demo.geojson``)
``safe``                  ``S2A_MSIL2A_20220824T033541_N0510_R..._T48RXU_....SAFE`` (L2A, 12 bands + SCL)
``safe_pre_fire_1``       ``pre_fire/S2A_MSIL2A_20220814...SAFE``: a pass 10 days before, no fire, the
                          cloud 1 km away (for the change detection and its per-pixel composite)
``safe_pre_fire_2``       ``pre_fire/S2A_MSIL2A_20220804...SAFE``: 20 days before, clear
``dem``                   ``dem.tif`` (30 m, float32 metres)
``uav_ortho``             ``uav/uav_ortho.tif`` (0.5 m, uint8 R,G,B,NIR; reflectance = DN/255)
``uav_road_mask``         ``uav/uav_road_mask.tif`` (0.5 m, uint8 1 = road)
``uav_road_lines``        ``uav/uav_road_lines.geojson`` (centrelines, ``condition`` good/poor)
``roads``                 ``roads.geojson`` (whole-AOI road network, ``highway`` tag)
``shelters``              ``shelters.geojson`` (points with ``name``)
``evacuees``              ``evacuees.geojson`` (start points on roads, ``name``, ``people``, ``mode``)
``truth``                 ``generation.json`` (stamp + ground truth: fire, wind, places, hashes)
``truth_landcover`` ...   ``truth/landcover.tif``, ``burned.tif``, ``active_fire.tif``, ``smoke.tif``
``quicklook``             ``quicklook.png`` (labelled overview map, marked SYNTHETIC)
``readme``                ``README_SYNTHETIC.txt`` (says the folder is synthetic)
========================  ==================================================================

Same seed -> same bytes (``generation.json`` lists every file's SHA-256). A complete
generation for the same seed and :data:`GENERATOR_VERSION` is reused; otherwise the files are
built in a temporary sibling folder and renamed into place, so ``out_dir`` is never half
written. Everything is labelled synthetic (raster tags ``SYNTHETIC=true``, GeoJSON property
``synthetic: true``, ``generation.json``).

Run: ``geofire synth demo --out DIR [--seed N] [--force]``.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import tempfile
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from geofire.errors import InputDataError

log = logging.getLogger(__name__)

GENERATOR_VERSION = "3"  # 2: evacuees carry their travel mode; 3: two pre-fire passes
DEFAULT_SEED = 20220824
PLATFORM = "Sentinel-2A"
#: MGRS tile of the site: zone 48, band R, 100 km square X (easting 600-700 km), U.
TILE = "T48RXU"
STAMP = "generation.json"

#: pre-fire passes: (days before the fire pass, cloud offset (u, v) in metres or None for clear)
PRE_FIRE_PASSES: tuple[tuple[int, tuple[float, float] | None], ...] = ((10, (900.0, -700.0)), (20, None))

_KEYS = ("aoi", "safe", "safe_pre_fire_1", "safe_pre_fire_2", "uav_ortho", "uav_road_mask", "uav_road_lines", "roads",
         "dem", "shelters", "evacuees", "truth", "truth_landcover", "truth_burned", "truth_active_fire",
         "truth_smoke")


# ---- GeoJSON (written by hand: RFC 7946, lon/lat, stable key order and precision) ----------

def _lonlat(xs: Any, ys: Any) -> tuple[np.ndarray, np.ndarray]:
    from pyproj import Transformer

    tr = Transformer.from_crs("EPSG:32648", "EPSG:4326", always_xy=True)
    lon, lat = tr.transform(np.asarray(xs, dtype="float64"), np.asarray(ys, dtype="float64"))
    return np.asarray(lon), np.asarray(lat)


def _coords_ll(local: Any) -> list[list[float]]:
    from geofire.synth import world as S

    arr = np.asarray(local, dtype="float64").reshape(-1, 2)
    lon, lat = _lonlat(*S.to_map(arr[:, 0], arr[:, 1]))
    return [[round(float(a), 7), round(float(b), 7)] for a, b in zip(lon, lat, strict=True)]


def _write_geojson(path: Path, name: str, features: list[dict[str, Any]]) -> Path:
    doc = {"type": "FeatureCollection", "name": name, "features": features}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=None, separators=(",", ":")) + "\n", encoding="utf-8")
    return path


def aoi_feature_collection() -> dict[str, Any]:
    """The demo AOI (lon/lat rectangle at the paper's site) as a GeoJSON dict."""
    from geofire.synth import world as S

    w, s, e, n = S.AOI_LONLAT
    ring = [[w, s], [e, s], [e, n], [w, n], [w, s]]
    return {"type": "FeatureCollection", "name": "demo_aoi", "features": [{
        "type": "Feature",
        "properties": {"name": "Jinyun Mountain demo AOI", "synthetic": True,
                       "note": "Synthetic geofire demo scenario at the site of the 2022-08-24 "
                               "Jinyun Mountain wildfire (Beibei, Chongqing); not real data."},
        "geometry": {"type": "Polygon", "coordinates": [ring]}}]}


def write_aoi(path: str | os.PathLike[str]) -> Path:
    """Write the demo AOI GeoJSON (``aoi/demo.geojson`` in the repository is this file)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(aoi_feature_collection(), indent=1) + "\n", encoding="utf-8")
    return p


# ---- helpers ---------------------------------------------------------------------------------

def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _files_under(p: Path) -> list[Path]:
    return sorted(q for q in p.rglob("*") if q.is_file()) if p.is_dir() else [p]


def _pt(local: tuple[float, float]) -> dict[str, float]:
    from geofire.synth import world as S

    x, y = S.to_map(*local)
    lon, lat = _lonlat(x, y)
    return {"x": round(float(x), 2), "y": round(float(y), 2), "lon": round(float(lon), 7), "lat": round(float(lat), 7)}


def _stamp_ok(out_dir: Path, seed: int) -> dict[str, Any] | None:
    sp = out_dir / STAMP
    if not sp.is_file():
        return None
    try:
        doc = json.loads(sp.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if doc.get("seed") != seed or doc.get("generator_version") != GENERATOR_VERSION or not doc.get("complete"):
        return None
    for rel, info in doc.get("files", {}).items():
        f = out_dir / rel
        if not f.is_file() or f.stat().st_size != info.get("bytes"):
            return None
    return doc


@contextmanager
def _lock(path: Path) -> Iterator[None]:
    """Exclusive advisory lock (POSIX ``flock``) so two processes never build the same folder at
    once; a no-op where ``fcntl`` does not exist."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows
        yield
        return
    with open(path, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _paths(out_dir: Path, doc: dict[str, Any]) -> dict[str, Path]:
    return {k: out_dir / v for k, v in doc["outputs"].items()}


# ---- the generator ---------------------------------------------------------------------------

def generate_demo(out_dir: Path, *, seed: int = DEFAULT_SEED, force: bool = False) -> dict[str, Path]:
    """Generate (or reuse) the synthetic demo scenario in ``out_dir``; return its files by key
    (see the module docstring). Deterministic: the same ``seed`` gives the same bytes."""
    out_dir = Path(out_dir)
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise InputDataError(f"generate_demo: seed must be a non-negative integer, got {seed!r}")
    seed = int(seed)
    if out_dir.exists() and not out_dir.is_dir():
        raise InputDataError(f"{out_dir}: exists and is not a folder; choose another output folder for the demo")
    if not force:
        doc = _stamp_ok(out_dir, seed)
        if doc is not None:
            log.info("demo scenario in %s is up to date (seed %d), reusing it", out_dir, seed)
            return _paths(out_dir, doc)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    with _lock(out_dir.parent / f".{out_dir.name}.lock"):
        if not force:  # another process may have finished it while we waited
            doc = _stamp_ok(out_dir, seed)
            if doc is not None:
                return _paths(out_dir, doc)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.tmp-", dir=out_dir.parent))
        try:
            t0 = time.perf_counter()
            doc = _generate_into(tmp, seed)
            log.info("generated the demo scenario in %.1f s", time.perf_counter() - t0)
            old = None
            if out_dir.exists():
                old = out_dir.parent / f".{out_dir.name}.old-{os.getpid()}"
                os.replace(out_dir, old)
            os.replace(tmp, out_dir)
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)
        finally:
            if tmp.exists():
                shutil.rmtree(tmp, ignore_errors=True)
    return _paths(out_dir, doc)


def _generate_into(root: Path, seed: int) -> dict[str, Any]:
    import geofire
    from geofire.grid import write_raster
    from geofire.synth import s2 as S2
    from geofire.synth import uav as U
    from geofire.synth import world as S
    from geofire.synth.safe import write_safe

    world = S.World(seed)
    clon, clat = (S.AOI_LONLAT[0] + S.AOI_LONLAT[2]) / 2, (S.AOI_LONLAT[1] + S.AOI_LONLAT[3]) / 2
    sun_az, sun_el = S.sun_position(S.SENSING_TIME, clon, clat)
    tags = {"SYNTHETIC": "true", "GENERATOR": f"geofire.synth.demo v{GENERATOR_VERSION}", "SEED": str(seed),
            "SCENARIO": "geofire demo: synthetic wildfire at Jinyun Mountain, Chongqing (not real data)"}
    out: dict[str, Path] = {}

    # AOI
    out["aoi"] = write_aoi(root / "aoi.geojson")

    # Sentinel-2 L2A
    s2 = S2.synthesize(world, sun_az, sun_el)
    g10, g20, g30 = S.scene_grid(10.0), S.scene_grid(20.0), S.scene_grid(30.0)
    out["safe"] = write_safe(root, level="L2A", baseline=S2.BASELINE, sensing_time=S.SENSING_TIME,
                             bands=s2.dn, crs=S.CRS_UTM, transform_10m=g10.transform, tile=TILE,
                             platform=PLATFORM, scl=s2.scl)

    # DEM (30 m block means of the 10 m terrain)
    dem30 = S2.block_mean(s2.dem10, 3).astype("float32")
    out["dem"] = write_raster(root / "dem.tif", dem30, g30, descriptions=["elevation_m"],
                              tags={**tags, "UNITS": "metre", "VERTICAL_DATUM": "synthetic (EGM96-like)"})

    # truth rasters
    tdir = root / "truth"
    tdir.mkdir()
    out["truth_landcover"] = write_raster(
        tdir / "landcover.tif", s2.cover10, g10, descriptions=["landcover"],
        tags={**tags, "CLASSES": "1 forest, 2 grass/shrub, 3 bare, 4 water, 5 village, 6 road (pre-fire)"})
    out["truth_burned"] = write_raster(tdir / "burned.tif", (s2.burned10 >= 0.5).astype("uint8"), g10,
                                       descriptions=["burned"],
                                       tags={**tags, "MEANING": "1 = burned (>= half the 10 m pixel)"})
    fire_cls = np.where(s2.fire20 >= S2.SATURATION_I, 2, np.where(s2.fire20 > 0, 1, 0)).astype("uint8")
    out["truth_active_fire"] = write_raster(tdir / "active_fire.tif", fire_cls, g20, descriptions=["active_fire"],
                                            tags={**tags, "MEANING": "1 = flaming, 2 = flaming with saturated B12"})
    out["truth_smoke"] = write_raster(tdir / "smoke.tif", np.round(s2.smoke10 * 100).astype("uint8"), g10,
                                      descriptions=["smoke_opacity_pct"],
                                      tags={**tags, "MEANING": "smoke opacity at B02, percent"})

    # UAV
    uav = U.render(world, sun_az, sun_el)
    gu = S.uav_grid(U.RES)
    udir = root / "uav"
    utags = {**tags, "SENSOR": "synthetic 4-band multispectral UAV camera",
             "ACQUISITION_TIME": S.SENSING_TIME.strftime("%Y-%m-%dT%H:%M:%SZ"),
             "REFLECTANCE_SCALE": repr(U.DN_SCALE), "BANDS": "red,green,blue,nir"}
    out["uav_ortho"] = write_raster(udir / "uav_ortho.tif", uav.image, gu, descriptions=["red", "green", "blue", "nir"],
                                    tags=utags)
    out["uav_road_mask"] = write_raster(udir / "uav_road_mask.tif", uav.road_mask, gu, descriptions=["road"],
                                        tags={**tags,
                                              "MEANING": "1 = road surface (centreline buffered by half the width)"},
                                        overview_resampling="nearest")
    feats = []
    for i, ln in enumerate(uav.lines):
        feats.append({"type": "Feature", "properties": {
            "id": i, "name": ln["name"], "highway": ln["highway"], "surface": ln["surface"],
            "condition": ln["condition"], "width_m": ln["width_m"], "synthetic": True},
            "geometry": {"type": "LineString", "coordinates": _coords_ll(list(ln["geometry"].coords))}})
    out["uav_road_lines"] = _write_geojson(udir / "uav_road_lines.geojson", "uav_road_lines", feats)

    # road network of the whole scene
    from shapely.geometry import LineString, box

    footprint = box(S.UAV_U0, S.UAV_V0, S.UAV_U0 + S.UAV_SIZE, S.UAV_V0 + S.UAV_SIZE)
    feats = []
    for i, w in enumerate(S.split_at_junctions(world.roads)):
        feats.append({"type": "Feature", "properties": {
            "id": i, "name": w.name, "highway": w.highway, "surface": w.surface, "condition": w.condition,
            "width_m": w.width_m, "oneway": "no", "in_uav": bool(LineString(w.coords).intersects(footprint)),
            "synthetic": True},
            "geometry": {"type": "LineString", "coordinates": _coords_ll(w.coords)}})
    out["roads"] = _write_geojson(root / "roads.geojson", "roads", feats)

    shel = S.shelters(world.roads)
    evac = S.evacuees(world.roads)

    def _points(items: list[dict[str, Any]], extra: Sequence[str]) -> list[dict[str, Any]]:
        return [{"type": "Feature",
                 "properties": {"id": i, "name": it["name"], **{k: it[k] for k in extra}, "synthetic": True},
                 "geometry": {"type": "Point", "coordinates": _coords_ll([it["uv"]])[0]}}
                for i, it in enumerate(items)]

    out["shelters"] = _write_geojson(root / "shelters.geojson", "shelters", _points(shel, ["kind", "capacity"]))
    out["evacuees"] = _write_geojson(root / "evacuees.geojson", "evacuees", _points(evac, ["people", "mode"]))

    # pre-fire passes (after everything else: they draw the scene noise after the fire pass's)
    from datetime import timedelta

    for k, (days, cloud_at) in enumerate(PRE_FIRE_PASSES, start=1):
        when = S.SENSING_TIME - timedelta(days=days)
        p_az, p_el = S.sun_position(when, clon, clat)
        pre = S2.synthesize(world, p_az, p_el, pre_fire=True, cloud_offset_m=cloud_at)
        (root / "pre_fire").mkdir(exist_ok=True)
        out[f"safe_pre_fire_{k}"] = write_safe(root / "pre_fire", level="L2A", baseline=S2.BASELINE,
                                               sensing_time=when, bands=pre.dn, crs=S.CRS_UTM,
                                               transform_10m=g10.transform, tile=TILE, platform=PLATFORM,
                                               scl=pre.scl)

    # labelled overview map
    from geofire.aoi import to_crs
    from geofire.synth.quicklook import write_quicklook

    w_, s_, e_, n_ = S.AOI_LONLAT
    out["quicklook"] = write_quicklook(root / "quicklook.png", s2, world, seed=seed,
                                       aoi_utm=to_crs(box(w_, s_, e_, n_), "EPSG:4326", S.CRS_UTM))

    out["readme"] = root / "README_SYNTHETIC.txt"
    out["readme"].write_text(
        "SYNTHETIC DATA - geofire demo scenario, generated by geofire.synth.demo "
        f"(generator v{GENERATOR_VERSION}, seed {seed}).\n"
        "A made-up wildfire at the site of the 2022-08-24 Jinyun Mountain fire (Beibei, Chongqing).\n"
        "The Sentinel-2 .SAFE, the UAV orthomosaic, the DEM and the vectors here are NOT real data.\n"
        "Ground truth and file hashes: generation.json. Documentation: docs/demo-scenario.md.\n",
        encoding="utf-8")

    # truth / stamp
    rows, cols = np.nonzero(s2.fire20 > 0)
    fx, fy = g20.pixel_to_map(rows, cols)
    srows, scols = np.nonzero(s2.fire20 >= S2.SATURATION_I)
    sx, sy = g20.pixel_to_map(srows, scols)
    head = S.to_map(*world.head_point())
    plume_dir = (S.WIND_FROM_DEG + 180.0) % 360.0

    def _xy(x: float, y: float) -> dict[str, float]:
        return _pt((float(x) - S.SCENE_X0, float(y) - S.SCENE_Y0))

    truth: dict[str, Any] = {
        "fire_source": {**_xy(sx.mean(), sy.mean()),
                        "meaning": "centroid of the saturated-B12 (hottest) active-fire pixels"},
        "active_front_centroid": {**_xy(fx.mean(), fy.mean()), "meaning": "centroid of all active-fire pixels (20 m)"},
        "ignition_point": {**_pt(S.ignition_uv()), "meaning": "where the fire started (upwind rear of the scar)"},
        "fire_head": _xy(*head),
        "active_fire_pixels_20m": int(rows.size),
        "saturated_pixels_20m": int(srows.size),
        "burned_area_ha": round(float(s2.burned10.sum()) * 100.0 / 1e4, 2),
        "wind_from_deg": S.WIND_FROM_DEG,
        "wind_speed_mps": S.WIND_SPEED_MPS,
        "plume_towards_deg": plume_dir,
        "sun_azimuth_deg": round(sun_az, 2), "sun_elevation_deg": round(sun_el, 2),
        "cloud": {**_pt(world.cloud_uv), "radius_m": world.cloud_radius, "height_m": world.cloud_height_m},
        "villages": [{"name": n, **_pt(S.tsp(t, s)), "radius_m": r} for n, (t, s, r) in S.VILLAGES.items()],
        "reservoir": {**_pt(S.tsp(S.RESERVOIR["t"], S.RESERVOIR["s"])), "water_level_m": world.lake_level},
        "shelters": [{"name": it["name"], **_pt(it["uv"])} for it in shel],
        "evacuees": [{"name": it["name"], "people": it["people"], **_pt(it["uv"])} for it in evac],
        "uav_footprint": [S.SCENE_X0 + S.UAV_U0, S.SCENE_Y0 + S.UAV_V0,
                          S.SCENE_X0 + S.UAV_U0 + S.UAV_SIZE, S.SCENE_Y0 + S.UAV_V0 + S.UAV_SIZE],
        "uav_buildings": uav.n_buildings,
        "uav_road_fraction": round(float(uav.road_mask.mean()), 5),
    }
    rel = {k: p.relative_to(root).as_posix() for k, p in out.items()}
    files: dict[str, dict[str, Any]] = {}
    for p in _files_under(root):
        files[p.relative_to(root).as_posix()] = {"bytes": p.stat().st_size, "sha256": _sha256(p)}
    doc = {
        "synthetic": True,
        "description": "Synthetic geofire demo scenario at the site of the 2022-08-24 Jinyun Mountain "
                       "wildfire (Beibei District, Chongqing, UTM 48N). Physically plausible, NOT real data.",
        "generator": "geofire.synth.demo", "generator_version": GENERATOR_VERSION,
        "geofire_version": geofire.__version__, "seed": seed, "complete": True,
        "crs": S.CRS_UTM,
        "scene": {"bounds": list(g10.bounds), "shape_10m": list(g10.shape),
                  "sensing_time": S.SENSING_TIME.strftime("%Y-%m-%dT%H:%M:%SZ"),
                  "platform": PLATFORM, "tile": TILE, "processing_baseline": S2.BASELINE, "product": out["safe"].name,
                  "boa_add_offset": -1000, "quantification": 10000},
        "aoi_lonlat": list(S.AOI_LONLAT),
        "truth": truth,
        "outputs": {**rel, "truth": STAMP},
        "files": files,
    }
    (root / STAMP).write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    out["truth"] = root / STAMP
    return doc

