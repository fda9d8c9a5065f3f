"""A real Dask cluster: a scheduler and two workers started as separate processes (`dask
scheduler`, `dask worker`), not a LocalCluster in the test process. On it: the road inference
fans its strips of tiles out to the workers, and `geofire run --executor dask --scheduler`
runs a two-workflow batch; both write the same bytes as the serial run."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rasterio
from rasterio.windows import Window

from geofire.workflow.executors import WorkerSettings

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
VEGAS = ROOT / "tests" / "data" / "roads" / "vegas" / "RGB-PanSharpen_AOI_2_Vegas_img0.tif"
#: Strips of the test orthos: 448 rows in tiles of 128 overlapping by 16 -> starts 0, 112, 224, 320.
TILE, OVERLAP, N_STRIPS = 128, 16, 4
#: Run records that name the run id, the run folder or the write time by design (not compared).
RUN_RECORDS = {"manifest.json", "run.log", "catalog.json", "item.json", "validation.json"}


# ---- the cluster: separate processes, always torn down ---------------------------------------


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    from distributed import Client

    from geofire.testing.dask_cluster import dask_cluster

    # what `local_cluster` gives its workers: one thread each for torch/OpenMP, numba and GDAL
    with dask_cluster(tmp_path_factory.mktemp("cluster"), 2, env=WorkerSettings().env()) as c:
        with Client(c.address, timeout=30) as client:
            c.worker_pids = set(client.run(os.getpid).values())
            # geofire's worker config reached them: no malloc trim setting (it slows torch down)
            assert set(client.run(os.environ.get, "MALLOC_TRIM_THRESHOLD_").values()) == {None}
        yield c
    assert all(p.poll() is not None for p in c.processes)  # torn down, the workers' own processes too
    end = time.monotonic() + 10
    while {pid for pid in c.worker_pids if _running(pid)} and time.monotonic() < end:
        time.sleep(0.2)
    assert not {pid for pid in c.worker_pids if _running(pid)}


def _running(pid: int) -> bool:
    """Whether ``pid`` is a live process (a zombie waiting to be reaped is not)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


@pytest.fixture
def restore_torch_threads():
    """The serial runs below set torch's thread count of this process to 1: put it back."""
    import torch

    n = torch.get_num_threads()
    yield
    torch.set_num_threads(n)


# ---- inputs ----------------------------------------------------------------------------------


def _crop(dst: Path, row: int, col: int, height: int = 448, width: int = 672) -> Path:
    """A window of the SpaceNet Vegas tile (real roads, RGB + alpha) as its own GeoTIFF."""
    with rasterio.open(VEGAS) as ds:
        w = Window(col, row, width, height)
        prof = ds.profile | {"width": width, "height": height, "transform": ds.window_transform(w),
                             "blockysize": 16}
        with rasterio.open(dst, "w", **prof) as out:
            out.write(ds.read(window=w))
            out.colorinterp = ds.colorinterp
    return dst


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _gpkg_digest(path: Path) -> str:
    """GeoPackages store a last-change timestamp: compare layers, geometries and attributes."""
    import pyogrio

    h = hashlib.sha256()
    for layer, _ in pyogrio.list_layers(path):
        df = pyogrio.read_dataframe(path, layer=layer)
        spatial = "geometry" in df.columns  # a GeoPackage may hold plain tables too
        h.update(layer.encode() + str(getattr(df, "crs", None)).encode())
        h.update(df.drop(columns="geometry" if spatial else []).to_json().encode())
        for g in df.geometry if spatial else ():
            h.update(g.wkb)
    return h.hexdigest()


def _output_hashes(run_dir: Path) -> dict[str, str]:
    return {p.relative_to(run_dir).as_posix(): _gpkg_digest(p) if p.suffix == ".gpkg" else _sha(p)
            for p in sorted(run_dir.rglob("*"))
            if p.is_file() and not (p.parent == run_dir and p.name in RUN_RECORDS)}


def _strip_tasks(stream: list[dict]) -> list[dict]:
    return [t for t in stream if str(t["key"]).startswith("geofire-roads-strip-")]


# ---- tests -----------------------------------------------------------------------------------


def test_road_inference_fans_out_to_worker_processes(cluster, tmp_path, restore_torch_threads):
    from distributed import Client, get_task_stream

    from geofire.parallel import cluster_active
    from geofire.roads.pipeline import segment_ortho

    ortho = _crop(tmp_path / "ortho.tif", 200, 300)
    opts = {"model": "bundled", "device": "cpu", "tile": TILE, "overlap": OVERLAP,
            "bands": ["red", "green", "blue", "alpha"]}
    assert not cluster_active()
    serial = segment_ortho(ortho, tmp_path / "s" / "p.tif", tmp_path / "s" / "m.tif", threads=1, fan_out=False,
                           **opts)
    with Client(cluster.address, timeout=30) as client, get_task_stream(client) as stream:
        assert cluster_active()  # a client in this process: segment_ortho finds it by itself
        fanned = segment_ortho(ortho, tmp_path / "d" / "p.tif", tmp_path / "d" / "m.tif", **opts)
        workers = set(client.scheduler_info()["workers"])
    assert not cluster_active()

    tasks = _strip_tasks(stream.data)
    assert len(tasks) == N_STRIPS and {t["worker"] for t in tasks} <= workers
    for name in ("road_probability", "road_mask"):
        assert _sha(fanned[name]) == _sha(serial[name]), name
    with rasterio.open(fanned["road_probability"]) as ds:
        prob = ds.read(1)
    with rasterio.open(fanned["road_mask"]) as ds:
        mask = ds.read(1)
    # real roads found, not a constant image: the equality above compares something
    assert prob.shape == (448, 672) and np.isfinite(prob).all() and prob.std() > 0.05
    assert 0.02 < (mask == 1).mean() < 0.6


def _workflow(folder: Path, name: str, row: int, col: int) -> Path:
    _crop(folder / f"{name}.tif", row, col)
    p = folder / f"{name}.yaml"
    p.write_text(f"""name: {name}
aoi: {ROOT / "aoi" / "vegas.geojson"}
reference_time: 2017-01-01T00:00:00Z
resolution_m: 1
roads:
  ortho: {name}.tif
  bands: [red, green, blue, alpha]
  model: bundled
  tile: {TILE}
  overlap: {OVERLAP}
  threads: 1
  ndvi_source: none
outputs:  # the roads steps' files are compared; the export's maps and projects name their run folder
  gpkg: false
  geojson: false
  qgis_project: false
  quicklooks: false
  animation: false
  stac: false
  print_map: false
  web_map: false
  sld: false
""")
    return p


def test_cli_batch_on_the_cluster_matches_serial(cluster, tmp_path, monkeypatch, restore_torch_threads):
    from distributed import Client, get_task_stream

    from geofire.parallel import cluster_active
    from geofire.workflow.executors import run_many

    (tmp_path / "wf").mkdir()
    wfs = [_workflow(tmp_path / "wf", "north", 0, 0), _workflow(tmp_path / "wf", "south", 700, 500)]
    serial_cwd, dask_cwd = tmp_path / "serial", tmp_path / "dask"
    serial_cwd.mkdir()
    dask_cwd.mkdir()
    monkeypatch.chdir(serial_cwd)
    assert not cluster_active()  # the serial baseline runs here, strips included
    serial = run_many(wfs, executor="serial")
    assert [s.status for s in serial] == ["succeeded", "succeeded"], [s.error for s in serial]

    cmd = [sys.executable, "-m", "geofire", "run", "--executor", "dask", "--scheduler", cluster.address,
           *map(str, wfs)]
    with Client(cluster.address, timeout=30) as client, get_task_stream(client) as stream:
        done = subprocess.run(cmd, cwd=dask_cwd, capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stdout + done.stderr

    keys = [str(t["key"]) for t in stream.data]
    aoi_tasks = [t for t in stream.data if str(t["key"]).startswith(("geofire-north-", "geofire-south-"))]
    assert len(aoi_tasks) == 2, keys
    # each AOI task fanned its ortho's strips out as sub-tasks on the same cluster
    assert len(_strip_tasks(stream.data)) == 2 * N_STRIPS, keys
    for s in serial:
        d = dask_cwd / "outputs" / s.name / "latest"
        assert d.is_dir(), done.stdout
        hs, hd = _output_hashes(Path(s.run_dir)), _output_hashes(d.resolve())
        assert {"rasters/road_probability.tif", "rasters/road_mask.tif"} <= set(hs)
        assert any(k.endswith(".gpkg") for k in hs)
        assert hs == hd, s.name
    assert (_output_hashes(Path(serial[0].run_dir))["rasters/road_probability.tif"]
            != _output_hashes(Path(serial[1].run_dir))["rasters/road_probability.tif"])
