from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from geofire.cli import main


def test_validate_reports_all_errors_with_lines(tmp_path, aoi_file, capsys):
    wf = tmp_path / "bad.yaml"
    wf.write_text(
        "name: demo\n"
        f"aoi: {aoi_file}\n"
        "reference_time: 2022-08-24T06:00:00Z\n"
        "resolution_m: ten\n"          # wrong type
        "colour: red\n"                # unknown key
        "roads:\n"
        "  vectors:\n"
        "    path: no/such/file.gpkg\n"  # missing file (if the roads section has it) or unknown key
    )
    wf2 = tmp_path / "bad2.yaml"
    wf2.write_text("name: demo\naoi: missing.geojson\nreference_time: 2022-08-24T06:00:00Z\n")
    assert main(["validate", str(wf)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert any(line.startswith(f"{wf}:4: resolution_m:") for line in err), err
    assert any(line.startswith(f"{wf}:5: colour:") and "unknown key" in line for line in err), err
    assert any(line.startswith(f"{wf}:7: roads.vectors") or line.startswith(f"{wf}:8: roads.vectors")
               for line in err), err
    assert main(["validate", str(wf2)]) == 2
    err2 = capsys.readouterr().err
    assert f"{wf2}:2: aoi: file not found" in err2


def test_validate_naive_time_and_bad_yaml(tmp_path, aoi_file, capsys):
    wf = tmp_path / "w.yaml"
    wf.write_text(f"name: x\naoi: {aoi_file}\nreference_time: 2022-08-24T06:00:00\n")
    assert main(["validate", str(wf)]) == 2
    assert "timezone" in capsys.readouterr().err
    wf.write_text("name: [unclosed\n")
    assert main(["validate", str(wf)]) == 2
    assert "not valid YAML" in capsys.readouterr().err


def test_validate_ok(tmp_path, aoi_file, capsys):
    wf = tmp_path / "w.yaml"
    wf.write_text(f"name: x\naoi: {aoi_file}\nreference_time: 2022-08-24T06:00:00+08:00\n")
    assert main(["validate", str(wf)]) == 0
    assert "OK" in capsys.readouterr().out


def test_schema_and_info(capsys):
    assert main(["schema"]) == 0
    schema = json.loads(capsys.readouterr().out)
    assert schema["additionalProperties"] is False
    assert {"name", "aoi", "reference_time"} <= set(schema["required"])
    assert main(["info", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert {"geofire", "gdal", "proj", "torch"} <= set(info)


def test_run_user_error_exit_code_2_without_traceback(tmp_path):
    wf = tmp_path / "w.yaml"
    wf.write_text("name: x\naoi: nothing.geojson\nreference_time: 2022-08-24T06:00:00Z\n")
    proc = subprocess.run([sys.executable, "-m", "geofire", "run", str(wf), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert "aoi: file not found" in proc.stderr


_ONE_ROAD = [[[119.9, 28.6], [120.1, 28.7]]]


def _routing_only_workflow(tmp_path, aoi_file, extra: str = "", roads: list = _ONE_ROAD,
                           start: str = "{id: a, lon: 119.95, lat: 28.62}",
                           shelter: str = "{id: s, lon: 120.05, lat: 28.68}"):
    """A workflow with only a routing section on primary roads given as lon/lat lines."""
    path = tmp_path / "roads.geojson"
    path.write_text(json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"highway": "primary", "name": "Valley Road"},
         "geometry": {"type": "LineString", "coordinates": line}} for line in roads]}))
    wf = tmp_path / "w.yaml"
    wf.write_text(
        f"name: x\naoi: {aoi_file}\nreference_time: 2022-08-24T06:00:00Z\n"
        "routing:\n"
        f"  road_vectors: {path}\n"
        f"  starts: [{start}]\n"
        f"  shelters: [{shelter}]\n"
        f"{extra}"
        "outputs: {quicklooks: false, animation: false, qgis_project: false}\n"
    )
    return wf


def test_validate_rejects_broken_wiring_before_running(tmp_path, aoi_file, capsys):
    """Routing that requires a fire forecast the workflow does not make: `validate` names the
    step and the product, and `run` refuses before it creates a run folder."""
    wf = _routing_only_workflow(tmp_path, aoi_file, "  fire: required\n")
    assert main(["validate", str(wf)]) == 2
    err = capsys.readouterr().err
    assert f"{wf}:4: routing: step 'routing' (section 'routing') needs 'fire_arrival'" in err
    assert "add the 'fire_spread' section" in err
    out = tmp_path / "out"
    assert main(["run", str(wf), "--out", str(out)]) == 2
    assert "needs 'fire_arrival'" in capsys.readouterr().err
    assert not out.exists() or not any(out.iterdir())


def test_routing_without_fire_is_a_static_plan_said_on_the_terminal(tmp_path, aoi_file, capsys):
    wf = _routing_only_workflow(tmp_path, aoi_file)
    assert main(["validate", str(wf)]) == 0
    out = tmp_path / "out"
    assert main(["-q", "run", str(wf), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "routing without fire: the workflow has no fire forecast" in err
    summary = json.loads((out / "latest/work/routing_summary.json").read_text())
    assert summary["arrival_raster"] is None
    assert [e["status"] for e in summary["evacuees"]] == ["ok"]
    # cached rerun: the notice is still said (the plan is still without fire)
    assert main(["-q", "run", str(wf), "--out", str(out)]) == 0
    assert "routing without fire" in capsys.readouterr().err


def test_flags_after_the_subcommand(tmp_path, aoi_file, capsys):
    wf = tmp_path / "w.yaml"
    wf.write_text(f"name: x\naoi: {aoi_file}\nreference_time: 2022-08-24T06:00:00Z\n")
    assert main(["validate", str(wf), "-q"]) == 0
    assert main(["-v", "validate", str(wf)]) == 0


def test_fail_on_trapped_exits_3_and_names_the_group(tmp_path, aoi_file, capsys, monkeypatch):
    """A group with no route is said on the terminal by name; --fail-on-trapped makes it exit 3."""
    from geofire.cli.main import EXIT_TRAPPED

    # two separate roads: the start's road does not reach the shelter's
    wf = _routing_only_workflow(tmp_path, aoi_file, roads=[[[119.90, 28.60], [119.96, 28.63]],
                                                           [[120.04, 28.67], [120.10, 28.70]]],
                                start="{id: farm, name: Hill farm, lon: 119.93, lat: 28.615}",
                                shelter="{id: s, lon: 120.07, lat: 28.685}")
    out = tmp_path / "out"
    assert main(["-q", "run", str(wf), "--out", str(out)]) == 0  # the run itself succeeded
    err = capsys.readouterr().err
    assert "1 group(s) WITHOUT A SAFE ROUTE" in err
    assert "Hill farm (farm): NO SAFE ROUTE" in err and "separate road network" in err
    assert main(["-q", "run", str(wf), "--out", str(out), "--fail-on-trapped"]) == EXIT_TRAPPED == 3
    assert (out / "latest/routes.geojson").exists()


def test_validate_and_run_refuse_a_grid_too_big_before_anything_is_written(tmp_path, aoi_file, capsys):
    wf = tmp_path / "w.yaml"
    wf.write_text(f"name: x\naoi: {aoi_file}\nreference_time: 2022-08-24T06:00:00Z\nmargin_m: 10000000\n")
    assert main(["validate", str(wf)]) == 2
    err = capsys.readouterr().err
    assert f"{wf}: resources:" in err and "GEOFIRE_MAX_GRID_PIXELS" in err
    out = tmp_path / "out"
    assert main(["run", str(wf), "--out", str(out)]) == 2
    assert "GEOFIRE_MAX_GRID_PIXELS" in capsys.readouterr().err
    assert not out.exists() or not any(out.rglob("*.tif"))


def test_run_json_summary_and_run_log(tmp_path, aoi_file, capsys):
    """`--json`: one JSON object on stdout a script can act on; the run folder keeps run.log with
    the run's INFO messages although the terminal showed only warnings."""
    wf = _routing_only_workflow(tmp_path, aoi_file, roads=[[[119.90, 28.60], [119.96, 28.63]],
                                                           [[120.04, 28.67], [120.10, 28.70]]],
                                start="{id: farm, name: Hill farm, lon: 119.93, lat: 28.615}",
                                shelter="{id: s, lon: 120.07, lat: 28.685}")
    out = tmp_path / "out"
    assert main(["run", str(wf), "--out", str(out), "--json", "--fail-on-trapped"]) == 3
    captured = capsys.readouterr()
    doc = json.loads(captured.out)  # stdout holds the JSON and nothing else
    assert doc["status"] == "succeeded" and doc["exit_code"] == 3 and doc["groups_without_safe_route"] == 1
    assert [s["name"] for s in doc["steps"]] == ["routing", "export"]
    assert any(n["kind"] == "trapped" and "Hill farm" in n["message"] for n in doc["notices"])
    assert "NO SAFE ROUTE" in captured.err  # still said on the terminal
    log_text = Path(doc["log"]).read_text()
    assert Path(doc["log"]).parent == Path(doc["run_dir"])
    assert "INFO" in log_text and "run succeeded" in log_text
    assert "Hill farm" in log_text  # the notice is in the log too


def test_piped_output_keeps_long_paths_on_one_line(tmp_path, aoi_file):
    deep = tmp_path / ("a-rather-long-folder-name-" * 4) / "out"
    wf = _routing_only_workflow(tmp_path, aoi_file)
    proc = subprocess.run([sys.executable, "-m", "geofire", "run", str(wf), "--out", str(deep)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert any(line.startswith(f"outputs: {deep}/") for line in proc.stdout.splitlines()), proc.stdout


def test_help_has_examples_and_lists_the_steps(capsys):
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    out = capsys.readouterr().out
    assert "examples:" in out and "geofire run workflows/demo.yaml --from fire_spread" in out
    assert "satellite, fire_products, roads, road_graph, fire_spread, routing" in " ".join(out.split())
