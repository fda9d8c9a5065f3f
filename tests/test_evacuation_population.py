"""A population raster (persons per cell, WorldPop / GHS-POP style) as evacuation demand:
synthetic GeoTIFFs with known values, read under the AOI, reprojected to the graph CRS, with
nodata and negative cells skipped; rounding that keeps each zone's people and vehicles; the
evacuation step end to end on a small road grid."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import rasterio
import shapely
from pyproj import Transformer
from rasterio.transform import from_origin

from geofire.errors import InputDataError
from geofire.evacuation.demand import (
    Source,
    sources_from_population_raster,
    vehicle_occupancy,
    whole_vehicles,
)

UTM = "EPSG:32648"  # the Jinyun AOI's UTM zone (tests/conftest.py)
X0, Y0 = 700_000.0, 3_305_000.0  # top-left corner of the UTM test rasters
CELL = 100.0


def _tif(path: Path, arr: np.ndarray, transform, crs: str | None, nodata: float | None = None) -> Path:
    with rasterio.open(path, "w", driver="GTiff", height=arr.shape[-2], width=arr.shape[-1],
                       count=1 if arr.ndim == 2 else arr.shape[0], dtype=arr.dtype, crs=crs,
                       transform=transform, nodata=nodata) as ds:
        ds.write(arr if arr.ndim == 3 else arr[None])
    return path


def _utm_raster(tmp_path: Path, arr: np.ndarray, **kw) -> Path:
    return _tif(tmp_path / "pop.tif", arr, from_origin(X0, Y0, CELL, CELL), UTM, **kw)


def _centre(row: int, col: int) -> tuple[float, float]:
    return X0 + (col + 0.5) * CELL, Y0 - (row + 0.5) * CELL


def test_every_cell_with_people_in_the_aoi_is_a_source_and_the_sum_is_kept(tmp_path):
    """A 40 x 40 raster and a triangular AOI over part of it: the sources are exactly the cells
    with people whose centre is in the triangle, at those centres, with the cell's people and
    people / occupancy vehicles; their people add up to those cells' sum."""
    rng = np.random.default_rng(3)
    arr = (rng.uniform(0, 4, (40, 40)) * (rng.uniform(size=(40, 40)) > 0.3)).astype("float32")
    path = _utm_raster(tmp_path, arr)
    aoi = shapely.Polygon([_centre(5, 5), _centre(5, 25), _centre(25, 5)]).buffer(30.0)
    pop = sources_from_population_raster(path, crs=UTM, aoi_geometry=aoi, persons_per_vehicle=2.5)
    expected = {f"pop-{r}-{c}": float(arr[r, c]) for r in range(40) for c in range(40)
                if arr[r, c] > 0 and aoi.intersects(shapely.Point(*_centre(r, c)))}
    got = {s.id: s for s in pop.sources}
    assert set(got) == set(expected) and len(expected) > 100
    assert pop.persons == pytest.approx(sum(expected.values()), rel=1e-12)
    assert sum(s.persons for s in pop.sources) == pytest.approx(sum(expected.values()), rel=1e-12)
    for sid, s in got.items():
        r, c = map(int, sid.split("-")[1:])
        assert (s.x, s.y) == pytest.approx(_centre(r, c), abs=1e-6)
        assert s.persons == pytest.approx(expected[sid])
        assert s.vehicles == pytest.approx(expected[sid] / 2.5)
        assert s.pooled
    # only the cells under the AOI's bounds were read, not the whole raster
    r0, c0, h, w = pop.window
    assert 4 <= r0 <= 5 and 4 <= c0 <= 5 and h <= 22 and w <= 22
    assert pop.negative_cells == 0


def test_cells_outside_the_aoi_are_dropped(tmp_path):
    """People everywhere; the AOI covers the 3 x 4 cells of rows 2-4, columns 6-9: only those."""
    arr = np.full((20, 20), 7.0, "float32")
    path = _utm_raster(tmp_path, arr)
    (x0, y1), (x1, y0) = _centre(2, 6), _centre(4, 9)
    aoi = shapely.box(x0 - 40, y0 - 40, x1 + 40, y1 + 40)
    pop = sources_from_population_raster(path, crs=UTM, aoi_geometry=aoi, persons_per_vehicle=2.5)
    assert sorted(s.id for s in pop.sources) == sorted(f"pop-{r}-{c}" for r in range(2, 5) for c in range(6, 10))
    assert pop.persons == pytest.approx(12 * 7.0)
    # without an AOI: the whole raster
    whole = sources_from_population_raster(path, crs=UTM, persons_per_vehicle=2.5)
    assert len(whole.sources) == 400 and whole.persons == pytest.approx(2800.0)


def test_a_lonlat_raster_lands_on_the_utm_graph_at_its_transformed_cell_centres(tmp_path):
    """WorldPop rasters are in EPSG:4326: a 0.001 degree grid over the Jinyun AOI, the graph in
    UTM 48N; each source is at pyproj's transform of its cell centre, and the AOI (given in
    UTM) selects the cells whose transformed centre is in it."""
    lon0, lat0, d = 106.37, 29.86, 0.001
    rng = np.random.default_rng(5)
    arr = rng.uniform(0.0, 3.0, (40, 40)).astype("float64")
    path = _tif(tmp_path / "wp.tif", arr, from_origin(lon0, lat0, d, d), "EPSG:4326")
    to_utm = Transformer.from_crs("EPSG:4326", UTM, always_xy=True)
    ring = [to_utm.transform(lon, lat) for lon, lat in
            [(106.38, 29.83), (106.40, 29.83), (106.40, 29.85), (106.38, 29.85)]]
    aoi = shapely.Polygon(ring)
    pop = sources_from_population_raster(path, crs=UTM, aoi_geometry=aoi, persons_per_vehicle=2.5)
    expected = {}
    for r in range(40):
        for c in range(40):
            x, y = to_utm.transform(lon0 + (c + 0.5) * d, lat0 - (r + 0.5) * d)
            if aoi.intersects(shapely.Point(x, y)):
                expected[f"pop-{r}-{c}"] = (x, y, arr[r, c])
    assert len(pop.sources) == len(expected) > 300
    for s in pop.sources:
        x, y, p = expected[s.id]
        assert s.x == pytest.approx(x, abs=1e-6) and s.y == pytest.approx(y, abs=1e-6)
        assert s.persons == pytest.approx(p)
    assert pop.persons == pytest.approx(sum(p for _, _, p in expected.values()), rel=1e-12)
    assert pop.window[2] < 40 and pop.window[3] < 40  # read under the AOI only


def test_nodata_nan_and_negative_cells_are_skipped(tmp_path):
    """The band's nodata value and NaN are no cells; a negative count is skipped and counted;
    zero is simply nobody."""
    arr = np.full((6, 6), 2.0, "float32")
    arr[0, :] = -99999.0  # declared nodata
    arr[1, 0], arr[1, 1] = np.nan, -3.0
    arr[2, 2] = 0.0
    path = _utm_raster(tmp_path, arr, nodata=-99999.0)
    pop = sources_from_population_raster(path, crs=UTM, persons_per_vehicle=2.5)
    ids = {s.id for s in pop.sources}
    assert len(ids) == 36 - 6 - 3 and not ids & {"pop-1-0", "pop-1-1", "pop-2-2"}
    assert not any(i.startswith("pop-0-") for i in ids)
    assert pop.persons == pytest.approx(27 * 2.0)
    assert pop.negative_cells == 1
    # integer rasters: the nodata value is masked too
    ints = np.array([[255, 4], [0, 9]], "uint8")
    pi = sources_from_population_raster(_tif(tmp_path / "i.tif", ints, from_origin(X0, Y0, CELL, CELL), UTM,
                                             nodata=255), crs=UTM, persons_per_vehicle=2.5)
    assert sorted(s.id for s in pi.sources) == ["pop-0-1", "pop-1-1"] and pi.persons == 13.0


def test_min_persons_and_band(tmp_path):
    arr = np.stack([np.full((4, 4), 0.2, "float32"), np.arange(16, dtype="float32").reshape(4, 4)])
    path = _utm_raster(tmp_path, arr)
    assert sources_from_population_raster(path, crs=UTM, persons_per_vehicle=2.5).persons == pytest.approx(3.2)
    b2 = sources_from_population_raster(path, crs=UTM, persons_per_vehicle=2.5, band=2, min_persons=5)
    assert b2.persons == sum(range(5, 16)) and len(b2.sources) == 11
    assert b2.below_min_cells == 4 and b2.below_min_persons == 1 + 2 + 3 + 4
    with pytest.raises(InputDataError, match="has 2 band"):
        sources_from_population_raster(path, crs=UTM, persons_per_vehicle=2.5, band=3)


def test_a_raster_without_a_crs_is_refused(tmp_path):
    path = _tif(tmp_path / "nocrs.tif", np.ones((3, 3), "float32"), from_origin(X0, Y0, CELL, CELL), None)
    with pytest.raises(InputDataError, match="has no CRS"):
        sources_from_population_raster(path, crs=UTM, persons_per_vehicle=2.5)


def test_a_raster_beside_the_aoi_is_refused_with_both_bounds(tmp_path):
    path = _utm_raster(tmp_path, np.ones((10, 10), "float32"))
    aoi = shapely.box(X0 + 50_000, Y0 + 50_000, X0 + 52_000, Y0 + 52_000)
    with pytest.raises(InputDataError, match="does not overlap the AOI") as e:
        sources_from_population_raster(path, crs=UTM, aoi_geometry=aoi, persons_per_vehicle=2.5)
    msg = str(e.value)
    assert "raster bounds (700000, 3.304e+06, 701000, 3.305e+06)" in msg
    assert "AOI bounds (750000, 3.355e+06, 752000, 3.357e+06)" in msg and "UTM zone 48N" in msg


def test_a_raster_without_people_in_the_aoi_is_refused(tmp_path):
    arr = np.zeros((10, 10), "float32")
    arr[0, 0] = 50.0  # people, but outside the AOI
    arr[5, 5] = -2.0
    path = _utm_raster(tmp_path, arr)
    aoi = shapely.box(X0 + 300, Y0 - 900, X0 + 900, Y0 - 300)
    with pytest.raises(InputDataError, match="holds no people in the AOI.*1 cell.*negative"):
        sources_from_population_raster(path, crs=UTM, aoi_geometry=aoi, persons_per_vehicle=2.5)


def test_sparse_cells_share_their_zones_vehicles_and_keep_its_people():
    """A thousand cells of a tenth of a person are 100 people, 40 vehicles at 2.5, not a
    thousand vehicles; a zone with a fifth of a person still gets one; households keep at
    least one vehicle each."""
    sparse = [Source(f"pop-0-{i}", float(i), 0.0, 0.1, 0.04, "a", pooled=True) for i in range(1000)]
    lone = [Source("pop-9-9", 0.0, 0.0, 0.2, 0.08, "b", pooled=True)]
    homes = [Source(f"building-{i}", 0.0, 0.0, 1.0, 0.4, "a") for i in range(3)]
    sources = sparse + lone + homes
    n = whole_vehicles(sources)
    occ = vehicle_occupancy(sources, n)
    assert n[:1000].sum() == 40 and n[1000] == 1 and list(n[1001:]) == [1, 1, 1]
    assert float((n * occ)[:1000].sum()) == pytest.approx(100.0)
    assert float(n[1000] * occ[1000]) == pytest.approx(0.2)
    assert list(occ[1001:]) == [1.0, 1.0, 1.0]
    assert float((n * occ).sum()) == pytest.approx(sum(s.persons for s in sources))


def test_config_takes_a_population_raster_as_the_evacuees(tmp_path):
    from geofire.stages.evacuation import STAGE, Config

    path = _utm_raster(tmp_path, np.ones((3, 3), "float32"))
    cfg = Config.model_validate({"population_raster": str(path), "population_band": 1,
                                 "shelters": [{"id": "s", "lon": 106.39, "lat": 29.84}]})
    assert path in STAGE.steps[0].input_files(cfg)
    with pytest.raises(ValueError, match="`evacuees_file`, `buildings_file` or `population_raster`"):
        Config.model_validate({"shelters": [{"id": "s", "lon": 106.39, "lat": 29.84}]})
    with pytest.raises(ValueError, match="population_band"):
        Config.model_validate({"population_raster": str(path), "population_band": 0,
                               "shelters": [{"id": "s", "lon": 106.39, "lat": 29.84}]})


def test_the_evacuation_step_runs_on_a_population_raster(tmp_path, aoi_file):
    """A 0.0025 degree WorldPop-like raster over (and beyond) the 2 km Jinyun AOI, a grid of
    roads, one shelter, no fire: every person of the cells in the AOI is in a vehicle, every
    zone's vehicles are its rounded people / occupancy, and everybody gets out."""
    from geofire.aoi import load_aoi
    from geofire.stages.evacuation_steps import run_evacuation
    from geofire.workflow.runner import make_context
    from geofire.workflow.schema import Workflow

    lines = [[[106.381, lat], [106.399, lat]] for lat in (29.834, 29.84, 29.846)]
    lines += [[[lon, 29.831], [lon, 29.849]] for lon in (106.384, 106.39, 106.396)]
    roads = tmp_path / "roads.geojson"
    roads.write_text(json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"highway": "residential"},
         "geometry": {"type": "LineString", "coordinates": ln}} for ln in lines]}))
    lon0, lat0, d = 106.375, 29.855, 0.0025
    arr = np.random.default_rng(11).uniform(0.0, 3.0, (12, 12)).astype("float32")
    arr[3, 3] = np.nan
    raster = _tif(tmp_path / "worldpop.tif", arr, from_origin(lon0, lat0, d, d), "EPSG:4326", nodata=np.nan)
    wf = Workflow.model_validate(
        {"name": "pop", "aoi": str(aoi_file), "reference_time": "2022-08-24T06:00:00Z", "resolution_m": 20,
         "evacuation": {"road_vectors": str(roads), "population_raster": str(raster), "fire": "none",
                        "shelters": [{"id": "s", "lon": 106.399, "lat": 29.846}], "zone_size_m": 1000,
                        "departure": {"curve": "immediate"}, "quicklook": False,
                        "traffic": {"horizon_h": 1.0, "step_s": 1.0}}},
        context={"base_dir": str(tmp_path), "check_files": True})
    aoi = load_aoi(wf.aoi)
    ctx = make_context(wf, "evacuation", aoi=aoi, run_dir=tmp_path / "run")
    out = run_evacuation(ctx)
    s = json.loads(out["evacuation_summary"].read_text())
    # the people of the cells whose centre is in the AOI, worked out here
    to_utm = Transformer.from_crs("EPSG:4326", aoi.crs, always_xy=True)
    geom = aoi.geometry
    cells = [(r, c) for r in range(12) for c in range(12) if math.isfinite(arr[r, c])
             and geom.intersects(shapely.Point(*to_utm.transform(lon0 + (c + 0.5) * d, lat0 - (r + 0.5) * d)))]
    people = float(sum(float(arr[r, c]) for r, c in cells))
    assert 40 < len(cells) < 144 and people > 50
    assert s["totals"]["not_connected_vehicles"] == 0
    assert s["totals"]["persons"] == pytest.approx(people, abs=0.01)
    for z in s["zones"]:
        assert z["vehicles"] == max(1, round(z["persons"] / 2.5))
    assert s["totals"]["vehicles"] == sum(z["vehicles"] for z in s["zones"]) < len(cells)
    sim = next(p for p in s["plans"] if p["name"] == "simultaneous")
    assert sim["safe_vehicles"] == s["totals"]["vehicles"]
    assert sim["safe_persons"] == pytest.approx(people, abs=0.01)
    assert any(n.kind == "no_fire" for n in ctx.notices)
