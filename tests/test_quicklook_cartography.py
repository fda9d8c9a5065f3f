"""One cartography for every quicklook (geofire.cartography): the export's map_*.png and GIF and
the stages' routes.png, road_graph.png, fire_spread_*.png and evacuation.png, drawn from small
synthetic inputs with 300 evacuees.

Each figure is checked as it was saved: ``plt.close`` is held back so the test can inspect the
figure objects after ``savefig`` (and the animation's figure after its last frame)."""

from __future__ import annotations

import re
from datetime import UTC, datetime, timedelta
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.colors import to_rgba
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.text import Text
from matplotlib.ticker import FuncFormatter
from matplotlib.transforms import Bbox
from PIL import Image

from geofire import cartography as C
from geofire.export import figures as F
from geofire.export import quicklooks as Q

CRS = "EPSG:32648"
X0, Y0 = 634000.0, 3300000.0
SIZE = 4000.0
REF = datetime(2022, 8, 24, 5, 0, tzinfo=UTC)
NAME = "Testville"
N_EVACUEES = 300
N_NO_ROUTE = 15
N_TRAPPED = 5
DATE = re.compile(r"\d{4}-\d{2}-\d{2} \d{2}:\d{2} UTC")
#: Legend entries a map may have, whatever the number of evacuees.
MAX_LEGEND_ENTRIES = 12
#: Where the one trapped group far from the fire stands (the GIF must ring it in every frame).
LONELY = (X0 + 3900.0, Y0 + 1000.0)


# ---- synthetic inputs ------------------------------------------------------------------------


def _lattice():
    """A 5 x 5 road lattice at 1 km, alternating good / poor / unknown condition."""
    import geopandas as gpd
    import shapely

    rows, geoms = [], []
    conds = ("good", "poor", "good", "unknown")
    k = 0
    for i in range(5):
        for j in range(5):
            for di, dj in ((1, 0), (0, 1)):
                if i + di > 4 or j + dj > 4:
                    continue
                a, b = (X0 + i * 1000.0, Y0 + j * 1000.0), (X0 + (i + di) * 1000.0, Y0 + (j + dj) * 1000.0)
                rows.append({"u": f"{i}_{j}", "v": f"{i + di}_{j + dj}", "condition": conds[k % 4],
                             "travel_time_s": 100.0, "length": 1000.0})
                geoms.append(shapely.LineString([a, b]))
                k += 1
    return gpd.GeoDataFrame(rows, geometry=geoms, crs=CRS)


def _arrival():
    """Fire arrival (minutes) of a circle spreading at 10 m/min from the south-west corner, on a 20 m grid."""
    from geofire.grid import GeoGrid

    grid = GeoGrid.from_bounds((X0, Y0, X0 + SIZE, Y0 + SIZE), 20.0, CRS)
    x, y = grid.cell_centres()
    a = (np.hypot(x - (X0 + 800.0), y - (Y0 + 800.0)) / 10.0).astype("float32")
    a[a > 180.0] = np.nan
    return a, grid


def _people(n: int = N_EVACUEES):
    """Evacuees (``status``, ``shelter_in_place_node``), their best routes and the shelters."""
    import geopandas as gpd
    import pandas as pd
    import shapely

    rng = np.random.default_rng(3)
    xy = np.column_stack([X0 + 1500 + rng.random(n) * 2300, Y0 + 1500 + rng.random(n) * 2300])
    status = np.array(["ok"] * n, dtype=object)
    refuge = np.array(["n1"] * n, dtype=object)
    n_no, n_tr = min(N_NO_ROUTE, n // 3), min(N_TRAPPED, max(n // 3, 1))
    status[:n_no + n_tr] = "no_safe_route"
    refuge[n_no:n_no + n_tr] = ""
    xy[n_no] = LONELY  # a trapped group far from the fire
    ids = [f"g{i}" for i in range(n)]
    ev = gpd.GeoDataFrame({"start_id": ids, "status": status, "shelter_in_place_node": refuge},
                          geometry=shapely.points(xy), crs=CRS)
    shelters = gpd.GeoDataFrame({"shelter_id": ["s1", "s2", "s3"], "name": ["North", "East", "Centre"]},
                                geometry=shapely.points([(X0 + 2000, Y0 + 4000), (X0 + 4000, Y0 + 2000),
                                                         (X0 + 3000, Y0 + 3000)]), crs=CRS)
    ok = np.flatnonzero(status == "ok")
    routes = []
    for i in ok:
        end = (X0 + 4000.0, Y0 + 2000.0) if i % 2 else (X0 + 2000.0, Y0 + 4000.0)
        line = shapely.LineString([tuple(xy[i]), (xy[i][0], end[1]), end])
        t = float(line.length / 1.4)
        for aware in (True, False):
            routes.append({"start_id": ids[i], "rank": 1, "fire_aware": aware, "travel_time_s": t,
                           "depart": pd.Timestamp(REF), "eta": pd.Timestamp(REF) + pd.Timedelta(seconds=t),
                           "eta_label": f"ETA +{t / 60:.1f} min", "geometry": line})
    return ev, gpd.GeoDataFrame(routes, geometry="geometry", crs=CRS), shelters


def _arrival_raster(tmp_path: Path) -> Path:
    from geofire.grid import write_raster

    a, grid = _arrival()
    return write_raster(tmp_path / "rasters" / "fire_arrival.tif", a, grid, descriptions=["fire_arrival"])


def _layers(n: int = N_EVACUEES) -> dict:
    from geofire import layers as L

    ev, routes, shelters = _people(n)
    return {L.ROAD_EDGES: _lattice(), L.ROUTES: routes, L.SHELTERS: shelters, L.EVACUEES: ev}


# ---- capturing the figures as saved ----------------------------------------------------------


@pytest.fixture
def figures(monkeypatch):
    """Saved PNGs' figures by file name (``saved``) and every figure closed (``closed``), kept open."""
    saved: dict[str, object] = {}
    closed: list[object] = []
    real_close, real_save = plt.close, C.save_figure

    def hold(fig=None):
        closed.append(fig)

    def save(fig, path, **kw):
        saved[Path(path).name] = fig
        return real_save(fig, path, **kw)

    monkeypatch.setattr(plt, "close", hold)
    monkeypatch.setattr(C, "save_figure", save)
    monkeypatch.setattr(F, "save_figure", save)
    yield saved, closed
    monkeypatch.undo()
    real_close("all")


@pytest.fixture
def export_figures(tmp_path, figures):
    """draw_all on the synthetic run with 300 evacuees: (saved figures, the GIF's figure, the outputs)."""
    saved, closed = figures
    out = Q.draw_all(tmp_path, _layers(), rasters=[_arrival_raster(tmp_path)], s2_stack=None, name=NAME,
                     synthetic=True, reference_time=REF, dpi=60, frames=3)
    gif_fig = [f for f in closed if f is not None and f not in saved.values()]
    assert len(gif_fig) == 1
    return saved, gif_fig[0], out


@pytest.fixture
def step_figures(tmp_path, figures):
    """The stages' images of the same inputs: {file name: figure}."""
    saved, closed = figures
    paths = {"routes.png": _plot_routes(tmp_path), "road_graph.png": _plot_road_graph(tmp_path),
             "evacuation.png": _plot_evacuation(tmp_path)}
    from geofire.spread.outputs import quicklook_frames

    a, grid = _arrival()
    frames, gif = quicklook_frames(a, grid, [0.0, 60.0, 120.0], tmp_path / "q", REF, synthetic=True, name=NAME)
    spread_fig = [f for f in closed if f is not None and f not in saved.values()]
    assert len(spread_fig) == 1 and len(frames) == 3
    assert len({Image.open(p).size for p in frames}) == 1  # one size: the GIF's frames
    out = dict(saved)
    out["fire_spread_*.png"] = spread_fig[0]
    return out, paths


def _planner_results(n: int):
    import networkx as nx
    import shapely

    from geofire.routing.csr import CSRGraph
    from geofire.routing.evacuation import Place, RoutePlanner, TravelModel

    G = nx.MultiDiGraph(crs=CRS)
    for _, r in _lattice().iterrows():
        a, b = list(r.geometry.coords)
        G.add_node(r["u"], x=a[0], y=a[1])
        G.add_node(r["v"], x=b[0], y=b[1])
        for u, v, p, q in ((r["u"], r["v"], a, b), (r["v"], r["u"], b, a)):
            G.add_edge(u, v, geometry=shapely.LineString([p, q]), length=1000.0)
    a, grid = _arrival()
    a = a - 60.0  # burning 600 m around the ignition at departure: the groups there have no way out
    tm = TravelModel.for_mode("drive", {"unknown": 10.0}, use_edge_speed=False)
    pl = RoutePlanner(CSRGraph.from_networkx(G), tm, arrival_min=a, grid=grid, safety_margin_s=0.0)
    rng = np.random.default_rng(5)
    starts = [Place(f"p{i}", X0 + 200 + rng.random() * 3600, Y0 + 200 + rng.random() * 3600, f"group {i}")
              for i in range(n)]
    shelters = [Place("s1", X0 + 4000.0, Y0 + 4000.0, "North-east"), Place("s2", X0 + 4000.0, Y0, "South-east")]
    return pl, pl.route_many(starts, shelters, k=2), shelters


def _plot_routes(tmp_path: Path, n: int = N_EVACUEES) -> Path:
    from geofire.routing.output import plot_routes

    pl, results, shelters = _planner_results(n)
    assert any(not r.routes for r in results) and any(r.routes for r in results)  # the fire traps some
    return plot_routes(tmp_path / f"routes_{n}.png" if n != N_EVACUEES else tmp_path / "routes.png", pl, results,
                       shelters, arrival_min=pl.arrival_min, grid=pl.grid, title=f"{NAME}: escape routes",
                       synthetic=True, reference_time=REF)


def _plot_road_graph(tmp_path: Path) -> Path:
    import networkx as nx

    from geofire.roads.pipeline import plot_road_graph

    G = nx.MultiDiGraph(crs=CRS)
    for _, r in _lattice().iterrows():
        (ax, ay), (bx, by) = list(r.geometry.coords)
        G.add_node(r["u"], x=ax, y=ay)
        G.add_node(r["v"], x=bx, y=by)
        G.add_edge(r["u"], r["v"], geometry=r.geometry, length=1000.0, condition=r["condition"], reversed=False)
    a, grid = _arrival()
    ndvi = np.clip(np.nan_to_num(a, nan=200.0) / 200.0, 0, 1)
    return plot_road_graph(G, tmp_path / "road_graph.png", title=f"{NAME}: road graph by NDVI condition",
                           synthetic=True, background=(ndvi, grid), valid_time=REF)


def _plot_evacuation(tmp_path: Path) -> Path:
    from geofire.evacuation.output import plot_evacuation
    from geofire.evacuation.simulate import LoadRow, SimResult, Trip
    from geofire.evacuation.staging import PlanOutcome

    geoms = {f"l{i}": g for i, g in enumerate(_lattice().geometry)}
    plans = []
    for name, shift in (("simultaneous", 0.0), ("staged", 300.0)):
        trips = [Trip(f"v{i}", "z1", "l0", shift + 10.0 * i, 2.0) for i in range(N_EVACUEES)]
        res = SimResult(status={t.id: "safe" for t in trips}, safe_s={t.id: t.depart_s + 600.0 for t in trips},
                        road_load=[LoadRow(f"l{i}", 0.0, 300.0, 5.0, 3.0, q, 4)
                                   for i, q in enumerate([0.0, 1.0, 3.0, 8.0, 25.0] * 4)])
        plans.append(PlanOutcome(name, {"z1": shift}, trips, res))
    return plot_evacuation(tmp_path / "evacuation.png", plans, "staged", geoms, total_persons=2.0 * N_EVACUEES,
                           title=f"{NAME}: {N_EVACUEES} vehicles", synthetic=True, reference_time=REF, crs=CRS)


# ---- what every map must have -----------------------------------------------------------------


def _maps(fig) -> list:
    """The map axes of a figure (ticks in km): every axes but a chart's."""
    return [ax for ax in fig.axes if isinstance(ax.xaxis.get_major_formatter(), FuncFormatter)]


def _main_title(fig) -> str:
    sup = fig.get_suptitle()
    return sup or fig.axes[0].get_title()


def _stamp(fig):
    stamps = [t for t in fig.texts if t.get_gid() == C.STAMP_GID]
    assert len(stamps) == 1, "no synthetic/real stamp"
    return stamps[0]


def _all_axes(fig) -> list:
    return [*fig.axes, *(c for ax in fig.axes for c in ax.child_axes)]


def _check_no_offsets(fig) -> None:
    fig.canvas.draw()
    for ax in _all_axes(fig):
        assert ax.xaxis.get_offset_text().get_text() == "", ax.get_title()
        assert ax.yaxis.get_offset_text().get_text() == "", ax.get_title()


def _check_title(fig, *, name: str = NAME) -> None:
    title = _main_title(fig)
    assert DATE.search(title), title
    assert name in title, title


def _check_stamp_covers_nothing(fig) -> None:
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    stamp = _stamp(fig)
    box = Bbox.union([stamp.get_bbox_patch().get_window_extent(r), stamp.get_window_extent(r)])
    others = []
    for ax in _all_axes(fig):
        others.append(ax.get_window_extent(r))
        for lab in [*ax.get_xticklabels(), *ax.get_yticklabels(), ax.xaxis.label, ax.yaxis.label, ax.title]:
            if lab.get_visible() and lab.get_text():
                others.append(lab.get_window_extent(r))
        if ax.get_legend() is not None:
            others.append(ax.get_legend().get_window_extent(r))
    for o in others:
        assert not box.overlaps(o), (stamp.get_text(), box, o)


def _check_furniture(fig) -> None:
    for ax in _maps(fig):
        texts = [t.get_text() for t in ax.texts]
        assert any(re.fullmatch(r"[\d.]+ k?m", t) for t in texts), f"no scale bar: {texts}"
        assert "N" in texts, "no north arrow"


def _legend_artists(ax) -> dict[str, list]:
    out: dict[str, list] = {}
    for a in [*ax.collections, *ax.lines, *ax.patches, *ax.images]:
        out.setdefault(a.get_label(), []).append(a)
    return out


def _same(c1, c2) -> bool:
    return np.allclose(to_rgba(c1), to_rgba(c2), atol=1e-3)


def _line_colour(a):
    return a.get_colors()[0] if hasattr(a, "get_colors") else a.get_color()


def _marker_colours(a):
    if hasattr(a, "get_offsets"):
        return a.get_facecolors()[0], a.get_edgecolors()[0]
    return a.get_markerfacecolor(), a.get_markeredgecolor()


def _check_legend_matches_map(fig) -> int:
    """Every legend entry has an artist on its map of the same label and colour; returns the
    number of entries checked."""
    n = 0
    for ax in fig.axes:
        leg = ax.get_legend()
        if leg is None:
            continue
        artists = _legend_artists(ax)
        for h, text in zip(leg.legend_handles, leg.get_texts(), strict=True):
            label = text.get_text()
            assert label in artists, f"legend entry {label!r} has nothing on the map"
            a = artists[label][0]
            if isinstance(h, Line2D) and h.get_marker() not in ("None", None, ""):
                face, edge = _marker_colours(a)
                assert _same(h.get_markerfacecolor(), face), label
                assert _same(h.get_markeredgecolor(), edge), label
            elif isinstance(h, Line2D):
                assert _same(h.get_color(), _line_colour(a)), label
            elif isinstance(h, Patch):
                assert not label.lower().startswith("fire"), f"{label}: a ramp drawn as one patch"
                assert _same(h.get_facecolor(), a.get_facecolors()[0]), label
            n += 1
    return n


def _fire_colorbars(fig) -> list:
    """Colour bars of the fire ramp, each of a mappable drawn on a map."""
    out = []
    for ax in _maps(fig):
        for a in [*ax.images, *ax.collections]:
            cb = getattr(a, "colorbar", None)
            if cb is not None and a.cmap.name == "geofire_fire":
                assert cb.mappable is a
                out.append(cb)
    return out


def _check_bounded_legends(fig) -> None:
    for ax in fig.axes:
        leg = ax.get_legend()
        if leg is not None:
            assert len(leg.get_texts()) <= MAX_LEGEND_ENTRIES, [t.get_text() for t in leg.get_texts()]


# ---- the export's map_*.png and GIF ---------------------------------------------------------


def test_export_maps_share_one_cartography(export_figures):
    saved, _, out = export_figures
    assert {"map_road_condition.png", "map_fire_spread.png", "map_routes.png", "map_overview.png"} <= set(saved)
    for name, fig in saved.items():
        _check_no_offsets(fig)
        _check_title(fig)
        _check_stamp_covers_nothing(fig)
        _check_furniture(fig)
        _check_bounded_legends(fig)
        assert _check_legend_matches_map(fig) >= 2, name
    for name in ("map_fire_spread.png", "map_routes.png", "map_overview.png"):
        assert _fire_colorbars(saved[name]), f"{name}: the fire ramp has no colour bar"
    # the people: counted per status in the legend, the groups without a safe route ringed in red
    texts = [t.get_text() for t in saved["map_routes.png"].axes[-1].get_legend().get_texts()]
    n_ok = N_EVACUEES - N_NO_ROUTE - N_TRAPPED
    assert f"{n_ok} with a safe route" in texts, texts
    assert f"{N_NO_ROUTE} without a safe route (shelter in place)" in texts, texts
    assert f"{N_TRAPPED} trapped (no route, no refuge)" in texts, texts
    rings = [c for c in saved["map_routes.png"].axes[-1].collections if c.get_gid() == "evacuees-trapped"]
    assert rings and _same(rings[0].get_edgecolors()[0], C.COLOURS["trapped"])


def test_map_routes_keeps_its_size_whatever_the_evacuees(tmp_path, figures):
    import geopandas as gpd

    from geofire import layers as L

    fire = Q.FireTimes(_arrival_raster(tmp_path), None)
    sizes = {}
    for n in (3, N_EVACUEES):
        lay = _layers(n)
        p = Q.routes_figure(tmp_path / f"routes_{n}.png", lay[L.ROUTES], lay[L.SHELTERS], lay[L.ROAD_EDGES], fire,
                            crs=CRS, synthetic=True, extent=(X0, Y0, X0 + SIZE, Y0 + SIZE), dpi=60, name=NAME,
                            reference_time=REF, evacuees=gpd.GeoDataFrame(lay[L.EVACUEES]))
        sizes[n] = Image.open(p).size
    (w3, h3), (w, h) = sizes[3], sizes[N_EVACUEES]
    assert w <= 20 * 60 and h <= 9 * 60, sizes  # inches x dpi
    assert abs(w - w3) <= 0.1 * w3 and abs(h - h3) <= 0.1 * h3, sizes


def test_gif_text_legible_and_trapped_in_every_frame(export_figures):
    _, fig, out = export_figures
    dpi = fig.dpi
    fig.canvas.draw()
    texts = [t for t in fig.findobj(Text) if t.get_visible() and t.get_text().strip()]
    assert texts
    small = [(t.get_text(), t.get_fontsize()) for t in texts if t.get_fontsize() * dpi / 72.0 < 11.0]
    assert not small, f"text under 11 px at {dpi} dpi: {small[:5]}"
    _check_title(fig)
    _check_stamp_covers_nothing(fig)
    _check_bounded_legends(fig)
    _check_legend_matches_map(fig)
    ax = _maps(fig)[0]
    assert any(c.get_gid() == "evacuees-trapped" for c in ax.collections)
    # the lonely trapped group (far from the fire) is ringed in red in every frame
    x, y = ax.transData.transform(LONELY)
    gif = Image.open(out["animation_fire_routes"])
    assert gif.size == tuple(int(v) for v in fig.canvas.get_width_height())
    row, col = int(round(gif.size[1] - y)), int(round(x))
    for i in range(gif.n_frames):
        gif.seek(i)
        win = np.asarray(gif.convert("RGB")).astype(int)[row - 9:row + 10, col - 9:col + 10]
        red = (win[..., 0] > 150) & (win[..., 1] < 70) & (win[..., 2] < 70)
        assert red.sum() >= 8, f"frame {i}: no red ring at the trapped group"


# ---- the stages' images ------------------------------------------------------------------------


def test_step_images_follow_the_map_cartography(step_figures):
    figs, paths = step_figures
    for name, fig in figs.items():
        _check_no_offsets(fig)
        _check_title(fig)
        _check_stamp_covers_nothing(fig)
        _check_furniture(fig)
        _check_bounded_legends(fig)
        if name != "fire_spread_*.png":
            assert _check_legend_matches_map(fig) >= 2, name
    for name in ("routes.png", "fire_spread_*.png"):
        assert _fire_colorbars(figs[name]), f"{name}: the fire is not on the fire ramp"
    ax = _maps(figs["routes.png"])[0]
    best = [c for c in ax.collections if c.get_label() == "best route"]
    assert best and _same(best[0].get_colors()[0], C.COLOURS["route"])  # routes blue, as on the maps
    road = [c for c in _maps(figs["road_graph.png"])[0].collections if c.get_label().startswith("good road")]
    assert road and _same(road[0].get_colors()[0], C.COLOURS["road_good"])
    w, h = Image.open(paths["routes.png"]).size
    assert w <= 14 * 110 and h <= 9 * 110, (w, h)  # 300 evacuees: no 300-row legend


def test_fire_ramp_is_red_to_yellow_and_matches_the_styles():
    from geofire.export import styles

    cmap = C.fire_cmap()
    early, late = cmap(0.0), cmap(1.0)
    assert early[0] > 0.4 and early[1] < 0.1  # dark red first ...
    assert late[0] > 0.9 and late[1] > 0.8  # ... pale yellow last (not reversed)
    assert [styles._hex(c) for c in styles.YLORRD] == list(C.FIRE_RAMP)
    for key, rgba in styles.PALETTE.items():
        if key in C.COLOURS:
            assert styles._hex(rgba) == C.COLOURS[key], key
    assert [(lo, hi, lab, styles._hex(c), w) for lo, hi, lab, c, w in styles._QUEUE_CLASSES] == list(C.QUEUE_CLASSES)
    assert C.fire_norm(-30.0, 90.0).vmin == -30.0 and C.fire_norm(10.0, 90.0).vmin == 0.0


def test_titles_say_place_and_valid_time():
    when = datetime(2022, 8, 24, 6, 0, tzinfo=UTC)
    assert C.map_title("Jinyun", "fire at +60 min", when) == "Jinyun: fire at +60 min, 2022-08-24 06:00 UTC"
    assert C.map_title("", "fire at +60 min", None) == "Fire at +60 min"
    assert C.utc(datetime(2022, 8, 24, 8, 0, tzinfo=UTC) - timedelta(hours=10)) == "2022-08-23 22:00 UTC"


def test_evacuee_classes():
    cls = C.evacuee_classes(["ok", "no_safe_route", "no_safe_route", "ok"], ["", "n7", None, ""])
    assert list(cls) == ["safe", "no_route", "trapped", "safe"]
    assert list(C.evacuee_classes(["ok", "no_safe_route"])) == ["safe", "no_route"]
