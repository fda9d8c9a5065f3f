"""geofire watch: an inbox file that can never be a scene (random bytes named ``.zip``) is
reported once, recorded in the state, and tried again only when its bytes change."""

from __future__ import annotations

import logging
import os
import shutil

import pytest
from test_watch_support import age, load_stand_in, make_safe, stand_in_steps, write_workflow, zip_safe

from geofire import cli
from geofire.scenes.local import UnreadableScene, scan_inbox
from geofire.workflow import loader, runner
from geofire.workflow.watch import Watcher, WatchState


def _random_zip(path, n: int = 50_000, seed: int = 7):
    import random

    path.write_bytes(random.Random(seed).randbytes(n))
    return path


@pytest.fixture
def env(tmp_path, aoi_file, monkeypatch):
    monkeypatch.setattr(runner, "ALL_STEPS", stand_in_steps(tmp_path / "calls.jsonl"))
    inbox = tmp_path / "inbox"
    inbox.mkdir()
    wf = write_workflow(tmp_path / "wf", aoi_file, inbox=inbox)
    state = tmp_path / "state" / "watch.sqlite"

    def watcher():
        return Watcher([wf], state_path=state, outputs_root=tmp_path / "outputs", loader=load_stand_in)

    return {"tmp": tmp_path, "inbox": inbox, "state": state, "watcher": watcher}


def _events(caplog, name):
    return [r.getMessage() for r in caplog.records if r.getMessage().startswith(f"event={name} ")]


def test_scan_tells_unreadable_from_incomplete(tmp_path):
    inbox = tmp_path / "inbox"
    inbox.mkdir()
    junk = _random_zip(inbox / "S2B_MSIL2A_20220824T000000_N0510_R000_T00XXX_20220824T000000.SAFE.zip")
    # still settling: waiting, like any fresh file
    scenes, pending = scan_inbox(inbox, settle_s=5)
    assert scenes == [] and "settle time" in pending[0].reason and not isinstance(pending[0], UnreadableScene)
    age(junk)
    scenes, pending = scan_inbox(inbox, settle_s=5)
    assert scenes == [] and len(pending) == 1
    item = pending[0]
    assert isinstance(item, UnreadableScene) and "not a zip file" in item.reason and item.stamp
    # a zip cut short (its central directory is at the end) is a download still arriving
    good = zip_safe(make_safe(tmp_path / "src"), tmp_path / "zips")
    junk.write_bytes(good.read_bytes()[:5000])
    age(junk)
    scenes, pending = scan_inbox(inbox, settle_s=5)
    assert not isinstance(pending[0], UnreadableScene) and "not a complete zip" in pending[0].reason
    # a readable zip without Sentinel-2 metadata is never going to be one
    shutil.make_archive(str(tmp_path / "other"), "zip", root_dir=tmp_path / "zips")
    os.replace(tmp_path / "other.zip", junk)
    age(junk)
    scenes, pending = scan_inbox(inbox, settle_s=5)
    assert isinstance(pending[0], UnreadableScene) and "MTD_MSIL" in pending[0].reason


def test_random_bytes_zip_reported_once(env, caplog):
    caplog.set_level(logging.INFO, logger="geofire.workflow.watch")
    junk = _random_zip(env["inbox"] / "S2B_MSIL2A_junk.SAFE.zip")
    w = env["watcher"]()
    r = w.run_once()  # fresh: settling
    assert r.runs == [] and r.unreadable == [] and len(r.waiting) == 1
    age(junk)
    r = w.run_once()
    assert r.runs == [] and r.waiting == []
    assert [(p, "not a zip file" in why) for _, p, why in r.unreadable] == [(os.fspath(junk), True)]
    assert len(_events(caplog, "unreadable")) == 1 and str(junk) in _events(caplog, "unreadable")[0]
    # the same bytes: not waited on, not reported again -- by this process or the next one
    for again in (w, env["watcher"]()):
        r = again.run_once()
        assert r.runs == [] and r.waiting == [] and r.unreadable == [] and r.new == []
    assert len(_events(caplog, "unreadable")) == 1
    st = WatchState(env["state"])
    rows = st.unreadable("t")
    assert [row["path"] for row in rows] == [os.fspath(junk)] and st.scenes("t") == []
    st.close()
    # other bytes under the same name: tried again (and reported again if still unusable)
    _random_zip(junk, seed=8)
    age(junk, 1800)
    assert len(env["watcher"]().run_once().unreadable) == 1
    # the real download replaces it: processed, and no longer recorded as unreadable
    good = zip_safe(make_safe(env["tmp"] / "staging"), env["tmp"] / "zips")
    os.replace(good, junk)
    age(junk, 900)
    r = env["watcher"]().run_once()
    assert len(r.succeeded) == 1 and r.unreadable == []
    st = WatchState(env["state"])
    assert st.unreadable() == []
    st.close()


def test_watch_cli_prints_the_unreadable_file(tmp_path, aoi_file, monkeypatch, capsys):
    monkeypatch.setattr(runner, "ALL_STEPS", stand_in_steps(tmp_path / "calls.jsonl"))
    monkeypatch.setattr(loader, "load_workflow", load_stand_in)
    monkeypatch.chdir(tmp_path)
    wf = tmp_path / "jinyun.yaml"
    wf.write_text(f"name: jinyun\naoi: {aoi_file}\nreference_time: 2022-08-24T06:00:00Z\n"
                  "satellite:\n  scene: null\n")
    inbox = tmp_path / "inbox"
    inbox.mkdir()
    junk = age(_random_zip(inbox / "download.zip"))
    argv = ["watch", "--once", "--inbox", str(inbox), "--settle", "1", str(wf)]
    assert cli.main(argv) == 0
    out = capsys.readouterr()
    assert "event=unreadable" in out.err and str(junk) in out.err and "not a zip file" in out.err
    assert "0 waiting" in out.out and "1 unreadable file(s)" in out.out
    assert cli.main(argv) == 0
    out = capsys.readouterr()
    assert "event=unreadable" not in out.err and "unreadable" not in out.out and "0 waiting" in out.out
