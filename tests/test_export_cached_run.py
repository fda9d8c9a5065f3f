"""A fully cached run folder holds every file of a fresh one: frames, GIFs, style sidecars and
the same STAC assets (through the real runner, with the real fire_spread and export steps)."""

from __future__ import annotations

import json
from pathlib import Path

from geofire.stages import fire_spread as spread_stage
from geofire.stages import outputs as export_stage
from geofire.stages.contract import Step
from geofire.testing.run_folder import make_fixture_run
from geofire.workflow import runner

#: What the fire_spread step writes; the stand-in leaves these to it.
_SPREAD_FILES = ("rasters/fire_arrival.tif", "rasters/burn_probability_2h.tif", "work/fire_spread.gpkg")


def _stand_in(ctx):
    """Every stage before fire spread: the fixture run folder without the fire-spread products."""
    fx = make_fixture_run(ctx.run_dir, name=ctx.name, size=120)
    for rel in _SPREAD_FILES:
        (ctx.run_dir / rel).unlink()
    return {k: v for k, v in fx.inputs.items() if v.exists()}


def _files(run_dir: Path) -> set[str]:
    return {p.relative_to(run_dir).as_posix() for p in run_dir.rglob("*") if p.is_file()}


def _asset_keys(run_dir: Path) -> set[str]:
    return set(json.loads((run_dir / "item.json").read_text())["assets"])


def test_fully_cached_run_is_as_complete_as_a_fresh_one(tmp_path, aoi_file, monkeypatch):
    monkeypatch.setattr(runner, "ALL_STEPS", [Step("stand_in", _stand_in, may_produce=("*",)),
                                              *spread_stage.STAGE.steps, *export_stage.STAGE.steps])
    wf = tmp_path / "cached.yaml"
    wf.write_text(
        f"name: cached\nsynthetic: true\naoi: {aoi_file}\nreference_time: 2022-08-24T06:00:00Z\nresolution_m: 10\n"
        "fire_spread:\n  horizon_h: 1\n  isochrone_interval_min: 30\n  ignition: {use_satellite: true}\n"
        "  fuel: {model: GR2}\n  wind: {from_deg: 225, speed_mps: 4}\n  ensemble: {members: 0}\n"
        "outputs:\n  animation_frames: 3\n  dpi: 50\n")
    out = tmp_path / "out"
    fresh = runner.run_workflow(wf, out_root=out)
    cached = runner.run_workflow(wf, out_root=out)
    assert {s.name: s.status for s in fresh.steps} == dict.fromkeys(("stand_in", "fire_spread", "export"), "ran")
    assert {s.name: s.status for s in cached.steps} == dict.fromkeys(("stand_in", "fire_spread", "export"),
                                                                     "skipped")
    files = _files(fresh.run_dir)
    # files the steps write without naming them as products: the test only means something if
    # the fresh run has them
    assert {"quicklooks/fire_spread.gif", "quicklooks/fire_spread_000.png", "rasters/fire_arrival.qml"} <= files
    assert _files(cached.run_dir) == files
    assert _asset_keys(cached.run_dir) == _asset_keys(fresh.run_dir)
    assert (cached.run_dir / "rasters/fire_arrival.qml").read_bytes() == (
        fresh.run_dir / "rasters/fire_arrival.qml").read_bytes()
    # the manifest names each step's other files, so the next reuse brings them again
    spread = {s["name"]: s for s in json.loads((cached.run_dir / "manifest.json").read_text())["steps"]}
    assert "quicklooks/fire_spread_000.png" in spread["fire_spread"]["files"]
    assert "rasters/fire_arrival.qml" in spread["export"]["files"]


def test_a_changed_side_file_reruns_its_step(tmp_path, aoi_file, monkeypatch):
    calls: list[str] = []

    def frames(ctx):
        calls.append("frames")
        ctx.path("quicklooks/frame_000.png").write_bytes(b"frame")
        p = ctx.path("work/frames.json")
        p.write_text("{}")
        return {"frames": p}

    monkeypatch.setattr(runner, "ALL_STEPS", [Step("frames", frames, may_produce=("*",))])
    wf = tmp_path / "w.yaml"
    wf.write_text(f"name: w\naoi: {aoi_file}\nreference_time: 2022-08-24T06:00:00Z\n")
    out = tmp_path / "out"
    first = runner.run_workflow(wf, out_root=out)
    (first.run_dir / "quicklooks/frame_000.png").write_bytes(b"edited")
    again = runner.run_workflow(wf, out_root=out)
    assert [s.status for s in again.steps] == ["ran"] and calls == ["frames", "frames"]
    assert (again.run_dir / "quicklooks/frame_000.png").read_bytes() == b"frame"
    (again.run_dir / "quicklooks/frame_000.png").unlink()
    third = runner.run_workflow(wf, out_root=out)
    assert [s.status for s in third.steps] == ["ran"]
    fourth = runner.run_workflow(wf, out_root=out)
    assert [s.status for s in fourth.steps] == ["skipped"]
    assert (fourth.run_dir / "quicklooks/frame_000.png").read_bytes() == b"frame"
