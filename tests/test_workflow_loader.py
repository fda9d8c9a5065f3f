"""Hostile workflow YAML: alias bombs, duplicate keys, lax numbers, odd paths, unreadable files."""

from __future__ import annotations

import os
import socket
import time
import typing
from pathlib import Path

import pytest
from pydantic import BaseModel

from geofire.cli import main
from geofire.errors import ConfigError
from geofire.workflow import loader
from geofire.workflow.loader import check_workflow, load_workflow
from geofire.workflow.schema import Workflow

WORKFLOWS = Path(__file__).resolve().parent.parent / "workflows"


def _head(aoi_file: Path) -> str:
    return f"name: x\naoi: {aoi_file}\nreference_time: 2022-08-24T06:00:00Z\n"


def _problems(path: Path) -> list[str]:
    wf, problems = check_workflow(path)
    assert wf is None
    return [str(p) for p in problems]


def _bomb(levels: int = 9, width: int = 9) -> str:
    names = "abcdefghijklmnopqrstuvwxyz"
    out = [f"{names[0]}: &{names[0]} [" + ", ".join(["x"] * width) + "]"]
    for i in range(1, levels):
        out.append(f"{names[i]}: &{names[i]} [" + ", ".join([f"*{names[i - 1]}"] * width) + "]")
    return "\n".join(out) + "\n"


def test_alias_bomb_is_refused_quickly_with_the_alias_line(tmp_path, aoi_file, monkeypatch):
    wf = tmp_path / "bomb.yaml"
    wf.write_text(_head(aoi_file) + "description:\n" + "".join("  " + ln + "\n" for ln in _bomb().splitlines()))
    seen: list[object] = []
    monkeypatch.setattr(Workflow, "model_validate", classmethod(lambda cls, *a, **k: seen.append(a)))
    t0 = time.perf_counter()
    problems = _problems(wf)
    assert time.perf_counter() - t0 < 5
    assert seen == []  # pydantic never sees the document
    # 9 x 9 aliases: level 6 (9**6 values) is the first past the limit, on line 4 + 6 = 10
    assert len(problems) == 1 and problems[0].startswith(f"{wf}:10: (yaml): alias *e makes the workflow more than")
    with pytest.raises(ConfigError, match="once its aliases are expanded"):
        load_workflow(wf)


def test_aliases_within_the_limit_are_expanded_once(tmp_path, aoi_file):
    wf = tmp_path / "ok.yaml"
    wf.write_text(_head(aoi_file) + "x_: &big\n" + "".join("  " + ln + "\n" for ln in _bomb(4, 9).splitlines()))
    problems = _problems(wf)  # 9**4 values: allowed, then an unknown key
    assert any(":4: x_: " in p and "unknown key" in p for p in problems), problems


def test_recursive_alias_and_deep_nesting_are_refused(tmp_path, aoi_file):
    wf = tmp_path / "rec.yaml"
    wf.write_text(_head(aoi_file) + "description: &n [1, *n]\n")
    assert _problems(wf) == [f"{wf}:4: (yaml): alias *n refers to the list or mapping it is in "
                             "(a recursive document); write the values out instead"]
    wf.write_text(_head(aoi_file) + "description: " + "[" * 5000 + "]" * 5000 + "\n")
    (problem,) = _problems(wf)
    assert f"{wf}:4: (yaml): lists and mappings nested more than" in problem


def test_merge_keys_still_work_and_report_lines(tmp_path, aoi_file):
    wf = tmp_path / "merge.yaml"
    wf.write_text(_head(aoi_file) + "outputs: &o\n  dpi: 100\nwatch:\n  <<: *o\n")
    problems = _problems(wf)
    assert any(p.startswith(f"{wf}:5: watch.dpi:") or p.startswith(f"{wf}:6: watch") for p in problems), problems


def test_duplicate_key_is_a_problem_with_both_lines(tmp_path, aoi_file):
    wf = tmp_path / "dup.yaml"
    wf.write_text(_head(aoi_file) + "resolution_m: 10\noutputs:\n  dpi: 100\n  dpi: 200\nresolution_m: 1000\n")
    problems = _problems(wf)
    assert f"{wf}:8: resolution_m: duplicate key (first at line 4); keep one of the two" in problems
    assert f"{wf}:7: outputs.dpi: duplicate key (first at line 6); keep one of the two" in problems
    assert main(["validate", str(wf)]) == 2
    wf.write_text(_head(aoi_file) + "outputs: {gpkg: true, gpkg: false}\n")
    assert _problems(wf) == [f"{wf}:4: outputs.gpkg: duplicate key (first at line 4); keep one of the two"]


@pytest.mark.parametrize("line, field", [
    ("fire_spread: {ensemble: {members: yes}}", "fire_spread.ensemble.members"),
    ("resolution_m: '10'", "resolution_m"),
    ("resolution_m: true", "resolution_m"),
    ("outputs: {dpi: 100.5}", "outputs.dpi"),
    ("outputs: {gpkg: 'yes'}", "outputs.gpkg"),
    ("outputs: {gpkg: 1}", "outputs.gpkg"),
    ("fire_spread: {calibration: {from_firms: true, bounds: [on, 2]}}", "fire_spread.calibration.bounds.0"),
    ("routing: {speeds_mps: {walk: off}}", "routing.speeds_mps.walk"),
    ("fire_spread: {fuel: {landcover_map: {'10': GR2}}}", "fire_spread.fuel.landcover_map"),
])
def test_numbers_must_be_numbers(tmp_path, aoi_file, line, field):
    wf = tmp_path / "lax.yaml"
    wf.write_text(_head(aoi_file) + line + "\n")
    problems = _problems(wf)
    assert any(p.startswith(f"{wf}:4: {field}") for p in problems), problems


def test_ints_are_still_valid_floats(tmp_path, aoi_file):
    wf = tmp_path / "ok.yaml"
    wf.write_text(_head(aoi_file) + "resolution_m: 20\nfire_spread: {calibration: {from_firms: false, "
                  f"perimeter: {aoi_file}, bounds: [1, 2]}}}}\n")
    w, problems = check_workflow(wf)
    assert problems == [] and w is not None
    assert w.resolution_m == 20.0 and isinstance(w.resolution_m, float)
    assert w.fire_spread is not None and w.fire_spread.calibration is not None
    assert w.fire_spread.calibration.bounds == (1.0, 2.0)


def _number_fields(model: type[BaseModel], seen: set[type]) -> list[str]:
    """Every int/float/bool inside a field type that is not a strict pydantic type."""
    lax: list[str] = []
    if model in seen:
        return lax
    seen.add(model)

    def walk(tp: object, where: str) -> None:
        if isinstance(tp, type) and issubclass(tp, BaseModel):
            lax.extend(_number_fields(tp, seen))
        elif tp in (int, float, bool):
            lax.append(where)
        elif typing.get_origin(tp) is typing.Annotated:
            base, *meta = typing.get_args(tp)
            if base in (int, float, bool) and any(getattr(m, "strict", False) for m in meta):
                return
            walk(base, where)
        else:
            for arg in typing.get_args(tp):
                walk(arg, where)

    for name, field in model.model_fields.items():
        where = f"{model.__name__}.{name}"
        strict = any(getattr(m, "strict", False) for m in field.metadata)
        if not strict:
            walk(field.annotation, where)
    return lax


def test_every_number_and_switch_field_is_strict():
    assert _number_fields(Workflow, set()) == []


@pytest.mark.parametrize("wf", sorted(WORKFLOWS.glob("*.yaml")), ids=lambda p: p.name)
def test_bundled_workflows_still_validate(wf):
    w, problems = check_workflow(wf, check_files=False)
    assert problems == [] and w is not None


def test_input_paths_must_be_regular_files_or_folders(tmp_path, aoi_file):
    wf = tmp_path / "w.yaml"
    wf.write_text("name: x\naoi: /dev/zero\nreference_time: 2022-08-24T06:00:00Z\n")
    (problem,) = _problems(wf)
    assert problem.startswith(f"{wf}:2: aoi: /dev/zero is a character device; an input must be a regular file")
    os.mkfifo(tmp_path / "pipe")
    wf.write_text(_head(aoi_file) + "fire_spread: {dem: pipe}\n")
    (problem,) = _problems(wf)
    assert problem.startswith(f"{wf}:4: fire_spread.dem: {tmp_path / 'pipe'} is a FIFO (named pipe); an input")
    sock = socket.socket(socket.AF_UNIX)
    try:
        sock.bind(str(tmp_path / "s"))
        wf.write_text(_head(aoi_file) + "fire_spread: {dem: s}\n")
        assert "is a socket" in _problems(wf)[0]
    finally:
        sock.close()
    (tmp_path / "loop").symlink_to(tmp_path / "loop")
    wf.write_text(_head(aoi_file) + f"fire_spread: {{dem: {tmp_path / 'loop'}}}\nroads: {{dem: loop}}\n")
    problems = _problems(wf)
    assert any(p.startswith(f"{wf}:4: fire_spread.dem:") and "symbolic link loop" in p for p in problems), problems
    assert any(p.startswith(f"{wf}:5: roads.dem:") for p in problems), problems
    wf.write_text(_head(aoi_file) + "fire_spread: {dem: " + "d" * 300 + ".tif}\nroads: {dem: ~nosuchuser12/x}\n")
    problems = _problems(wf)
    assert any(p.startswith(f"{wf}:4: fire_spread.dem: cannot use") for p in problems), problems
    assert any(p.startswith(f"{wf}:5: roads.dem: cannot expand") for p in problems), problems
    # a folder is a fine input (.SAFE scenes, inboxes)
    wf.write_text(_head(aoi_file) + f"fire_spread: {{dem: {tmp_path}}}\n")
    assert check_workflow(wf)[1] == []


def test_unreadable_workflow_files_are_problems_not_crashes(tmp_path, capsys):
    cases = {}
    bad = tmp_path / "latin1.yaml"
    bad.write_bytes(b"name: x\ndescription: caf\xe9\n")
    cases[bad] = "not UTF-8 text (byte 0xe9 at offset 24); save the workflow as UTF-8"
    folder = tmp_path / "folder.yaml"
    folder.mkdir()
    cases[folder] = "workflow path is a folder"
    loop = tmp_path / "loop.yaml"
    loop.symlink_to(loop)
    cases[loop] = "workflow path is a symbolic link loop"
    broken = tmp_path / "broken.yaml"
    broken.symlink_to(tmp_path / "nothing")
    cases[broken] = "broken symbolic link"
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)
    cases[fifo] = "workflow path is a FIFO (named pipe), not a regular file"
    cases[Path("/dev/zero")] = "workflow path is a character device"
    for path, message in cases.items():
        problems = _problems(path)
        assert len(problems) == 1 and problems[0].startswith(f"{path}:") and message in problems[0], problems
        with pytest.raises(ConfigError, match=str(path)):
            load_workflow(path)
        assert main(["validate", str(path)]) == 2
        err = capsys.readouterr().err
        assert "unexpected" not in err and "Traceback" not in err
    assert _problems(bad)[0].startswith(f"{bad}:2: (file)")


def test_oversized_workflow_file_is_not_read(tmp_path, monkeypatch):
    big = tmp_path / "big.yaml"
    big.write_text("name: x\n")
    monkeypatch.setattr(loader, "MAX_FILE_BYTES", 4)
    (problem,) = _problems(big)
    assert "a workflow is a short YAML file" in problem


@pytest.mark.parametrize("value", [".inf", "-.inf", ".nan"])
def test_infinite_or_nan_numbers_are_problems(tmp_path, value):
    from geofire.workflow.loader import check_workflow

    aoi = tmp_path / "aoi.geojson"
    aoi.write_text('{"type": "Polygon", "coordinates": [[[106.4, 29.8], [106.5, 29.8], [106.5, 29.9], [106.4, 29.8]]]}')
    wf = tmp_path / "w.yaml"
    wf.write_text(f"name: x\naoi: {aoi}\nreference_time: 2022-08-24T06:00:00Z\nmargin_m: {value}\n")
    model, problems = check_workflow(wf)
    assert model is None
    assert [(p.line, p.field) for p in problems] == [(4, "margin_m")]
    assert "finite number" in problems[0].message
