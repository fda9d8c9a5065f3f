"""Helpers for the watch / scenes / executor tests (no tests here).

* :func:`make_safe` writes a tiny real-layout Sentinel-2 L2A ``.SAFE`` (``geofire.synth.safe``)
  over the shared test AOI (Jinyun Mountain, UTM 48N);
* :class:`StandInWorkflow` is the real :class:`~geofire.workflow.schema.Workflow` with a
  test-only ``satellite`` section (``scene: Path``) and a ``watch`` section, and
  :func:`load_stand_in` loads one from YAML;
* :func:`stand_in_steps` are three small steps with the real contract: ``satellite`` reads the
  scene (and fails with an InputDataError on a corrupt one), ``road_graph`` does not depend on
  it, ``fire_spread`` needs both. Every call is appended to a log file so tests (and processes
  other than the test's) can count reruns.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import yaml
from affine import Affine

from geofire.config import InputPath, Section
from geofire.errors import InputDataError
from geofire.scenes.config import WatchConfig
from geofire.stages.contract import Step
from geofire.workflow.schema import Workflow

#: Upper-left corner (EPSG:32648) inside the conftest AOI (x 633304..635263, y 3300770..3302963).
UL = (633800.0, 3302400.0)
FAR_UL = (733800.0, 3302400.0)  # 100 km east: outside the AOI
T0 = datetime(2022, 8, 24, 3, 35, 41, tzinfo=UTC)


def make_safe(parent: Path, *, day: int = 0, baseline: str = "05.10", ul: tuple[float, float] = UL,
              size: int = 24, value: int = 2000, all_bands: bool = False) -> Path:
    """A 24 x 24 px (240 m) L2A product sensed ``day`` days after 2022-08-24 (bands B04, B08,
    B12, or every L2A band with ``all_bands``)."""
    from geofire.sentinel2.bands import BY_NAME, L2A_BANDS
    from geofire.synth.safe import write_safe

    h = w = size
    rng = np.random.default_rng(day * 100 + int(baseline.replace(".", "")))
    names = L2A_BANDS if all_bands else ("B04", "B08", "B12")
    bands = {}
    for b in names:
        f = BY_NAME[b].resolution_m // 10
        bands[b] = (value + rng.integers(0, 500, (-(-h // f), -(-w // f)))).astype("uint16")
    b20 = bands["B12"]
    return write_safe(parent, level="L2A", baseline=baseline, sensing_time=T0 + timedelta(days=day),
                      bands=bands, crs="EPSG:32648",
                      transform_10m=Affine(10, 0, ul[0], 0, -10, ul[1]),
                      scl=np.full(b20.shape, 4, "uint8"))


def age(path: Path, seconds: float = 3600.0) -> Path:
    """Set mtimes of ``path`` (and everything under it) ``seconds`` into the past: 'settled'."""
    t = time.time() - seconds
    for p in [path, *(path.rglob("*") if path.is_dir() else [])]:
        os.utime(p, (t, t))
    return path


def corrupt_band(safe: Path, band: str = "B04") -> Path:
    """Overwrite a band file with zeros of the same size (passes the manifest size check)."""
    jp2 = next(safe.rglob(f"*_{band}_*.jp2"))
    jp2.write_bytes(b"\0" * jp2.stat().st_size)
    return jp2


class StandInSatellite(Section):
    scene: InputPath | None = None
    fail_on: str | None = None  # product id substring: the satellite step raises a plain bug


class StandInWorkflow(Workflow):
    satellite: StandInSatellite | None = None  # type: ignore[assignment]
    watch: WatchConfig | None = None


def load_stand_in(path: Path) -> Workflow:
    from geofire.workflow.loader import _Loader

    path = Path(path)
    data = yaml.load(path.read_text(), Loader=_Loader)
    return StandInWorkflow.model_validate(data, context={"base_dir": path.resolve().parent, "check_files": True})


def write_workflow(folder: Path, aoi_file: Path, *, name: str = "t", inbox: Path | None = None,
                   stac: Path | None = None, extra_watch: str = "", scene: Path | None = None,
                   aoi_line: str | None = None) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    lines = [f"name: {name}", aoi_line or f"aoi: {aoi_file}", "reference_time: 2022-08-24T06:00:00Z",
             "satellite:", f"  scene: {scene}" if scene else "  scene: null", "watch:", "  settle_s: 5"]
    if inbox is not None:
        lines.append(f"  inbox: [{inbox}]")
    if stac is not None:
        lines.append(f"  stac_catalog: [{stac}]")
    lines += [f"  {x}" for x in extra_watch.splitlines() if x.strip()]
    p = folder / f"{name}.yaml"
    p.write_text("\n".join(lines) + "\n")
    return p


def stand_in_steps(call_log: Path, *, slow_flag: Path | None = None) -> list[Step]:
    """satellite -> (road_graph) -> fire_spread, logging every call to ``call_log``."""

    def log_call(step: str, ctx) -> None:
        with open(call_log, "a") as fh:
            fh.write(json.dumps({"step": step, "workflow": ctx.name,
                                 "scene": str(ctx.config.scene) if ctx.config else None,
                                 "pid": os.getpid()}) + "\n")

    def satellite(ctx):
        log_call("satellite", ctx)
        scene = ctx.config.scene
        if scene is None:
            raise InputDataError("satellite.scene is not set")
        if ctx.config.fail_on and ctx.config.fail_on in scene.name:
            raise RuntimeError("simulated bug")
        if slow_flag is not None and slow_flag.with_suffix(".go").exists():
            slow_flag.write_text("started")
            time.sleep(120)
        value = _read_scene_mean(scene)
        p = ctx.path("work/s2_stack.json")
        p.write_text(json.dumps({"scene": scene.name, "mean_b04": value}))
        return {"s2_stack": p}

    def road_graph(ctx):
        log_call("road_graph", ctx)
        p = ctx.path("work/road_graph.json")
        p.write_text(json.dumps({"edges": 3, "aoi": ctx.aoi.bounds}))
        return {"road_graph": p}

    def fire_spread(ctx):
        log_call("fire_spread", ctx)
        s2 = json.loads(ctx.inputs["s2_stack"].read_text())
        roads = json.loads(ctx.inputs["road_graph"].read_text())
        p = ctx.path("rasters/fire_arrival.json")
        p.write_text(json.dumps({"from": s2["scene"], "edges": roads["edges"]}))
        return {"fire_arrival": p}

    def sat_files(cfg):  # cfg: the workflow's satellite section
        return [cfg.scene] if cfg is not None and cfg.scene else []

    return [
        Step("satellite", satellite, section="satellite", input_files=sat_files, enabled=lambda cfg: True,
             satellite_dependent=True, may_produce=("*",)),
        # every stand-in sees the satellite section (for its call log); only `satellite` is keyed on it
        Step("road_graph", road_graph, section="satellite", sections=(), enabled=lambda cfg: True,
             may_produce=("*",)),
        Step("fire_spread", fire_spread, section="satellite", sections=(), enabled=lambda cfg: True,
             needs=("s2_stack", "road_graph"), satellite_dependent=True, may_produce=("*",)),
    ]


def _read_scene_mean(scene: Path) -> float:
    """Mean DN of B04 from a .SAFE folder or zip (what a real reader would trip over)."""
    import rasterio

    if scene.suffix.lower() == ".json":  # a STAC item: follow its 'product' asset
        item = json.loads(scene.read_text())
        href = Path(item["assets"]["product"]["href"])
        return _read_scene_mean(href if href.is_absolute() else (scene.parent / href).resolve())
    if scene.suffix.lower() == ".zip":
        import zipfile

        with zipfile.ZipFile(scene) as zf:
            member = next(n for n in zf.namelist() if "_B04_" in n)
        src = f"/vsizip/{scene}/{member}"
    else:
        src = str(next(scene.rglob("*_B04_*.jp2")))
    try:
        with rasterio.open(src) as ds:
            return float(ds.read(1).mean())
    except rasterio.errors.RasterioIOError as exc:
        raise InputDataError(f"{scene.name}: cannot read band B04 ({src}): {exc}") from exc


def calls(call_log: Path) -> list[dict]:
    if not call_log.exists():
        return []
    return [json.loads(line) for line in call_log.read_text().splitlines() if line.strip()]


def zip_safe(safe: Path, dst_dir: Path) -> Path:
    """Zip a .SAFE folder the way the Copernicus Data Space delivers it (NAME.SAFE.zip)."""
    dst_dir.mkdir(parents=True, exist_ok=True)
    base = dst_dir / safe.name
    out = shutil.make_archive(str(base), "zip", root_dir=safe.parent, base_dir=safe.name)
    return Path(out)
