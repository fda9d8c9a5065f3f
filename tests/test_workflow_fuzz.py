"""Fuzz `geofire validate` with random workflow YAML: it answers 0 or 2, never a traceback.

Documents mix the workflow's real keys (top level and every section, at any depth) with random
keys, values of every YAML kind (YAML 1.1 booleans, numeric strings, NaN, paths to devices),
nesting, shared subtrees (written as anchors and aliases), repeated keys and raw text lines.
"""

from __future__ import annotations

import builtins
import os
import typing
from pathlib import Path

import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import BaseModel

from geofire.cli import main
from geofire.workflow.schema import Workflow


def _keys(model: type[BaseModel], out: set[str]) -> set[str]:
    for name, field in model.model_fields.items():
        out.add(name)
        todo = [field.annotation]
        while todo:
            tp = todo.pop()
            if isinstance(tp, type) and issubclass(tp, BaseModel) and not out.issuperset(tp.model_fields):
                _keys(tp, out)
            todo.extend(typing.get_args(tp))
    return out


KEYS = sorted(_keys(Workflow, set()))
SECTIONS = ["satellite", "roads", "fire_spread", "routing", "outputs", "watch"]

scalars = st.one_of(
    st.none(), st.booleans(), st.integers(-10**20, 10**20), st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
    st.sampled_from(["yes", "no", "on", "off", "10", "1e3", "0x1F", "~", "null", ".nan", "-.inf", "2022-08-24",
                     "2022-08-24T06:00:00Z", "2022-08-24T06:00:00", "/dev/zero", "/dev/null", ".", "..", "~root/x",
                     "~nosuchuser12/x", "x" * 300, "EPSG:32648", "EPSG:4326", "GR2", "walk", "auto", "a\x00b"]),
)
keys = st.one_of(st.sampled_from(KEYS), st.text(max_size=8), st.integers(-3, 3), st.booleans())


def _tree(leaves: st.SearchStrategy[typing.Any]) -> st.SearchStrategy[typing.Any]:
    return st.recursive(leaves, lambda kids: st.one_of(st.lists(kids, max_size=4),
                                                      st.dictionaries(keys, kids, max_size=5)), max_leaves=20)


@st.composite
def documents(draw: st.DrawFn, aoi: str) -> str:
    shared = draw(st.lists(_tree(scalars), max_size=3))  # reused subtrees -> anchors and aliases
    values = _tree(st.one_of(scalars, st.sampled_from(shared)) if shared else scalars)
    doc: dict[typing.Any, typing.Any] = {}
    if draw(st.booleans()):
        doc.update(name="fz", aoi=aoi, reference_time="2022-08-24T06:00:00Z")
    for section in draw(st.lists(st.sampled_from(SECTIONS), max_size=3, unique=True)):
        doc[section] = draw(st.dictionaries(st.sampled_from(KEYS), values, max_size=6))
    doc.update(draw(st.dictionaries(keys, values, max_size=4)))
    if not draw(st.integers(0, 9)):
        doc = draw(values)  # not a mapping at all
    try:
        text = yaml.safe_dump(doc, sort_keys=False, allow_unicode=draw(st.booleans()))
    except yaml.YAMLError:
        text = "name: x\n"
    lines = text.splitlines()
    for _ in range(draw(st.integers(0, 3))):  # raw edits: repeated lines, random text, aliases
        extra = draw(st.one_of(st.sampled_from(lines or [""]), st.text(max_size=30),
                               st.sampled_from(["resolution_m: 1000", "x: &a [1, 2]", "y: *a", "z: *nope",
                                                "<<: {name: y}", "? [a, b]\n: 1", "n: !!python/object:os.system x",
                                                "t: !!binary aGk=", "s: !!set {a, b}", "---", "%YAML 1.1"])))
        lines.insert(draw(st.integers(0, len(lines))), extra)
    return "\n".join(lines) + "\n"


@st.composite
def workflow_bytes(draw: st.DrawFn, aoi: str) -> bytes:
    text = draw(documents(aoi))
    data = text.encode("utf-8", errors="surrogatepass")
    if not draw(st.integers(0, 19)):
        data += draw(st.binary(max_size=8))  # possibly not UTF-8
    return data


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                  HealthCheck.too_slow, HealthCheck.data_too_large])
@given(data=st.data())
def test_validate_never_crashes(tmp_path, aoi_file, capsys, monkeypatch, data):
    monkeypatch.chdir(tmp_path)
    written: list[str] = []
    real_open = builtins.open
    real_os_open = os.open

    def spy_open(file, mode="r", *args, **kwargs):
        if isinstance(file, (str, os.PathLike)) and any(c in mode for c in "wax+"):
            written.append(os.path.abspath(file))
        return real_open(file, mode, *args, **kwargs)

    def spy_os_open(path, flags, *args, **kwargs):
        if flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT | os.O_APPEND | os.O_TRUNC):
            written.append(os.path.abspath(path))
        return real_os_open(path, flags, *args, **kwargs)

    monkeypatch.setattr(builtins, "open", spy_open)
    monkeypatch.setattr(os, "open", spy_os_open)
    wf = tmp_path / "fuzz.yaml"
    wf.write_bytes(data.draw(workflow_bytes(str(aoi_file))))
    written.clear()
    rc = main(["validate", str(wf)])
    out = capsys.readouterr()
    assert rc in (0, 2), (rc, out.err, wf.read_bytes()[:2000])
    assert "Traceback" not in out.err and "unexpected, please report" not in out.err, (out.err, wf.read_bytes()[:2000])
    if rc == 2:
        assert out.err.strip(), "exit 2 without a problem printed"
        assert all(line.startswith(f"{wf}:") for line in out.err.strip().splitlines()), out.err
    tmp = str(Path(tmp_path).resolve())
    assert all(os.path.realpath(p).startswith(tmp) for p in written), written
