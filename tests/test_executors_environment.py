"""Many workflows (serial and Dask executors): a full disk, a read-only output disk or a
permission denied is reported as for one run -- the path and what to do, exit 2 -- never as a
crash with a traceback; a real crash still is one (exit 1)."""

from __future__ import annotations

import errno
import os
import site
from pathlib import Path

import pytest

from geofire.cli.main import main
from geofire.stages.contract import Step
from geofire.workflow import executors, runner

TESTS = Path(__file__).resolve().parent

#: what the stand-in step raises, by the workflow's description
FAULTS = {
    "enospc": lambda p: OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), p),
    "erofs": lambda p: OSError(errno.EROFS, os.strerror(errno.EROFS), p),
    "eacces": lambda p: PermissionError(errno.EACCES, os.strerror(errno.EACCES), p),
    # GDAL's errors carry no errno, only the system's message
    "gdal": lambda p: OSError(f"{p}: {os.strerror(errno.ENOSPC)}"),
    "crash": lambda p: RuntimeError("a bug"),
}
ADVICE = {"enospc": "the disk is full", "erofs": "the file system is read-only",
          "eacces": "check the permissions", "gdal": "the disk is full"}


def _write(ctx):
    p = ctx.path("work/s2_stack.tif")
    if ctx.config in FAULTS:  # the workflow's description
        raise FAULTS[ctx.config](os.fspath(p))
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_bytes(b"ok")
    return {"s2_stack": p}


STEPS = [Step("satellite", _write, section="description", sections=(), enabled=lambda cfg: True,
              satellite_dependent=True, may_produce=("*",))]


def install_steps():
    """Run on each worker: the stand-in step replaces the real ones there too."""
    runner.ALL_STEPS = STEPS
    return os.getpid()


def _workflows(folder: Path, descriptions: list[str]) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    aoi = folder / "aoi.geojson"
    aoi.write_text('{"type": "FeatureCollection", "features": [{"type": "Feature", "properties": {}, '
                   '"geometry": {"type": "Polygon", "coordinates": [[[106.38, 29.83], [106.395, 29.83], '
                   '[106.395, 29.842], [106.38, 29.842], [106.38, 29.83]]]}}]}')
    out = []
    for i, desc in enumerate(descriptions):
        p = folder / f"w{i}.yaml"
        p.write_text(f"name: w{i}\ndescription: {desc}\naoi: aoi.geojson\n"
                     "reference_time: 2022-08-24T06:00:00Z\nresolution_m: 20\n")
        out.append(p)
    return out


def _check(summary: executors.RunSummary, fault: str) -> None:
    assert summary.status == "failed"
    if fault == "crash":
        assert summary.error_kind == "crash" and "RuntimeError: a bug" in (summary.error or "")
        return
    assert summary.error_kind == "environment", summary.error
    err = summary.error or ""
    assert ADVICE[fault] in err and "work/s2_stack.tif" in err and "Traceback" not in err
    assert str(summary).startswith(f"{summary.name}: FAILED")


def test_serial_executor_maps_environment_errors(tmp_path, monkeypatch):
    monkeypatch.setattr(runner, "ALL_STEPS", STEPS)
    monkeypatch.chdir(tmp_path)
    faults = ["enospc", "erofs", "eacces", "gdal", "crash"]
    out = executors.run_many(_workflows(tmp_path / "wf", ["fine", *faults]), executor="serial")
    assert out[0].ok
    for summary, fault in zip(out[1:], faults, strict=True):
        _check(summary, fault)


@pytest.mark.parametrize(("faults", "code"), [(["enospc"], 2), (["erofs", "eacces"], 2), (["eacces", "crash"], 1)])
def test_many_workflows_exit_as_one_run_would(tmp_path, monkeypatch, capsys, faults, code):
    monkeypatch.setattr(runner, "ALL_STEPS", STEPS)
    monkeypatch.chdir(tmp_path)
    wfs = _workflows(tmp_path / "wf", ["fine", *faults])
    assert main(["-q", "run", *map(str, wfs)]) == code
    text = " ".join(capsys.readouterr().out.split())  # the console wraps long lines
    assert "w0: succeeded" in text and "unexpected" not in text
    for i, fault in enumerate(faults, start=1):
        assert f"w{i}: FAILED" in text and (fault == "crash" or ADVICE[fault] in text)


@pytest.mark.slow
def test_dask_executor_maps_environment_errors_on_the_workers(tmp_path, monkeypatch):
    monkeypatch.setattr(runner, "ALL_STEPS", STEPS)
    monkeypatch.chdir(tmp_path)
    faults = ["enospc", "erofs", "eacces", "gdal", "crash"]
    wfs = _workflows(tmp_path / "wf", ["fine", *faults])
    cluster = executors.local_cluster(1)
    try:
        from distributed import Client

        with Client(cluster) as client:
            client.run(site.addsitedir, str(TESTS))
            workers = set(client.run(install_steps).values())
            out = executors.run_many(wfs, executor="dask", client=client)
    finally:
        cluster.close()
    assert out[0].ok and os.getpid() not in workers
    assert {s.worker.rsplit(":", 1)[1] for s in out} <= {str(p) for p in workers}
    for summary, fault in zip(out[1:], faults, strict=True):
        _check(summary, fault)
