"""Run folders: the output folder check, independent run folders, SIGTERM, the debris of killed
runs and errors of the machine (disk full, read-only, permission denied) -- with stand-in steps."""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import pytest

from geofire.cli.main import _environment_error, main
from geofire.errors import ConfigError
from geofire.grid import GeoGrid, atomic_output
from geofire.sentinel2.ingest import BlockWriter
from geofire.stages.contract import Step
from geofire.workflow import runner


def _workflow(tmp: Path, aoi_file: Path) -> Path:
    wf = tmp / "t.yaml"
    wf.write_text(f"name: t\naoi: {aoi_file}\nreference_time: 2022-08-24T06:00:00Z\n")
    return wf


@pytest.fixture
def steps(tmp_path, monkeypatch):
    """Two steps: a reads in_a.txt into work/a.txt; b turns a's output into work/b.txt."""
    in_a = tmp_path / "in_a.txt"
    in_a.write_text("A1")
    calls: list[str] = []

    def appending(name, read):  # writes work/<name>.txt: what ``read`` returns + "-><name>"
        def run(ctx):
            calls.append(name)
            p = ctx.path(f"work/{name}.txt")
            p.write_text(read(ctx) + f"->{name}")
            return {f"{name}_out": p}
        return run

    monkeypatch.setattr(runner, "ALL_STEPS", [
        Step("a", appending("a", lambda ctx: in_a.read_text()), input_files=lambda wf: [in_a], may_produce=("*",)),
        Step("b", appending("b", lambda ctx: ctx.inputs["a_out"].read_text()), needs=("a_out",),
             may_produce=("*",)),
    ])
    return {"in_a": in_a, "calls": calls}


def _tree(root: Path) -> dict[str, bytes | None]:
    return {p.relative_to(root).as_posix(): (p.read_bytes() if p.is_file() else None) for p in root.rglob("*")}


# ---- 1. the output folder ------------------------------------------------------------------------


def test_a_users_folder_is_refused_before_anything_is_written(tmp_path, aoi_file, steps, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "catalog.json").write_text('{"mine": true}')
    before = _tree(out)
    assert main(["-q", "run", str(_workflow(tmp_path, aoi_file)), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "not empty and geofire did not write it" in err and "catalog.json" in err
    assert f"--out {out / 't'}" in err  # says how to proceed
    assert _tree(out) == before and steps["calls"] == []


@pytest.mark.parametrize("kind", ["folder", "file"])
def test_latest_that_is_not_a_symlink_is_refused(tmp_path, aoi_file, steps, kind):
    out = tmp_path / "out"
    runner.run_workflow(_workflow(tmp_path, aoi_file), out_root=out)
    (out / "latest").unlink()
    if kind == "folder":
        (out / "latest").mkdir()
    else:
        (out / "latest").write_text("mine")
    before = _tree(out)
    with pytest.raises(ConfigError, match=f"latest is a {kind}, not a symlink"):
        runner.run_workflow(_workflow(tmp_path, aoi_file), out_root=out, force=True)
    assert _tree(out) == before and steps["calls"] == ["a", "b"]


def test_out_that_is_a_file_exits_2_with_its_path(tmp_path, aoi_file, steps, capsys):
    out = tmp_path / "out.txt"
    out.write_text("mine")
    assert main(["-q", "run", str(_workflow(tmp_path, aoi_file)), "--out", str(out)]) == 2
    assert f"output folder {out} is a file" in capsys.readouterr().err
    assert out.read_text() == "mine"


def test_geofire_folders_are_accepted(tmp_path, aoi_file, steps):
    wf = _workflow(tmp_path, aoi_file)
    empty = tmp_path / "empty"
    empty.mkdir()
    runner.run_workflow(wf, out_root=empty)
    assert (empty / runner.MARKER).is_file()
    runner.run_workflow(wf, out_root=empty)  # marked
    (empty / runner.MARKER).unlink()  # a folder written before the marker: its run folders say so
    r = runner.run_workflow(wf, out_root=empty)
    assert r.status == "succeeded" and (empty / runner.MARKER).is_file()
    locked_only = tmp_path / "locked"  # a first run killed right after taking the lock
    locked_only.mkdir()
    (locked_only / ".lock").write_text("pid 1")
    assert runner.run_workflow(wf, out_root=locked_only).status == "succeeded"


# ---- 2. independent run folders ------------------------------------------------------------------


def test_editing_a_reused_file_in_place_leaves_the_previous_run_alone(tmp_path, aoi_file, steps):
    wf, out = _workflow(tmp_path, aoi_file), tmp_path / "out"
    r1 = runner.run_workflow(wf, out_root=out)
    r2 = runner.run_workflow(wf, out_root=out)
    assert [s.status for s in r2.steps] == ["skipped", "skipped"]
    reused = r2.run_dir / "work/b.txt"
    assert reused.stat().st_ino != (r1.run_dir / "work/b.txt").stat().st_ino
    assert reused.stat().st_mtime_ns == (r1.run_dir / "work/b.txt").stat().st_mtime_ns  # copy2-like
    with open(reused, "r+") as fh:  # an in-place edit (a QGIS edit session writes this way)
        fh.write("EDITED")
    assert (r1.run_dir / "work/b.txt").read_text() == "A1->a->b"
    # the edited file is not reused: the next run makes it again
    r3 = runner.run_workflow(wf, out_root=out)
    assert (r3.run_dir / "work/b.txt").read_text() == "A1->a->b"


def test_clone_falls_back_to_a_copy_and_reports_a_full_disk(tmp_path, monkeypatch):
    src, dst = tmp_path / "src.bin", tmp_path / "dst.bin"
    src.write_bytes(b"x" * 10_000)
    seen: list[int] = []

    def no_clone(fd, request, arg):
        seen.append(request)
        raise OSError(errno.EOPNOTSUPP, "Operation not supported")

    monkeypatch.setattr(runner.fcntl, "ioctl", no_clone)
    runner._clone_file(src, dst)
    assert dst.read_bytes() == src.read_bytes() and seen == [runner._FICLONE]
    assert dst.stat().st_ino != src.stat().st_ino

    def full(fd, request, arg):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(runner.fcntl, "ioctl", full)
    with pytest.raises(OSError) as info:
        runner._clone_file(src, dst)
    assert info.value.errno == errno.ENOSPC


# ---- 3. SIGTERM is Ctrl-C --------------------------------------------------------------------------

_SCRIPT = textwrap.dedent("""
    import signal, sys, time
    from pathlib import Path
    # as in a terminal: a shell starts background jobs with SIGINT ignored, which Python keeps
    signal.signal(signal.SIGINT, signal.default_int_handler)
    from geofire.cli.main import main
    from geofire.grid import atomic_output
    from geofire.stages.contract import Step
    from geofire.workflow import runner

    def quick(ctx):
        p = ctx.path("work/quick.txt"); p.write_text("1"); return {"quick": p}

    def slow(ctx):
        p = ctx.path("work/slow.gpkg")
        with atomic_output(p) as tmp:
            tmp.write_text("half")
            Path(sys.argv[3]).write_text("started")
            time.sleep(60)
        return {"slow": p}

    runner.ALL_STEPS = [Step("quick", quick, may_produce=("*",))]
    if sys.argv[4] == "slow":
        runner.ALL_STEPS.append(Step("slow", slow, may_produce=("*",)))
    sys.exit(main(["-q", "run", sys.argv[1], "--out", sys.argv[2]]))
""")


def _start_slow_run(tmp_path: Path, aoi_file: Path) -> tuple[list[str], Path, Path, subprocess.Popen[bytes]]:
    script = tmp_path / "run.py"
    script.write_text(_SCRIPT)
    out, flag = tmp_path / "out", tmp_path / "started"
    cmd = [sys.executable, str(script), str(_workflow(tmp_path, aoi_file)), str(out), str(flag)]
    subprocess.run([*cmd, "quick"], check=True)
    proc = subprocess.Popen([*cmd, "slow"], stderr=subprocess.PIPE)
    deadline = time.time() + 60
    while not flag.exists() and time.time() < deadline:
        time.sleep(0.05)
    assert flag.exists(), "the slow step never started"
    return cmd, out, (out / "latest").resolve(), proc


def _newest_run(out: Path) -> Path:
    return max(d for d in out.iterdir() if runner._RUN_ID.fullmatch(d.name))


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_sigterm_stops_a_run_like_ctrl_c(tmp_path, aoi_file, signum):
    _, out, good, proc = _start_slow_run(tmp_path, aoi_file)
    os.kill(proc.pid, signum)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err.decode()
    assert "interrupted" in err.decode()
    assert (out / "latest").resolve() == good
    stopped = _newest_run(out)
    manifest = json.loads((stopped / "manifest.json").read_text())
    assert manifest["status"] == "interrupted" and manifest["finished_at"]
    assert not [p for p in stopped.rglob("*") if runner._STAGING_FILE.fullmatch(p.name)]  # cleaned on the way out


# ---- 4. the debris of killed runs ------------------------------------------------------------------


def test_the_staging_names_are_those_the_atomic_writers_use(tmp_path):
    with atomic_output(tmp_path / "road_graph.gpkg") as tmp:
        tmp.write_text("")
        for name in (tmp.name, tmp.name + "-journal", tmp.name + ".aux.xml"):
            assert runner._STAGING_FILE.fullmatch(name), name
    with atomic_output(tmp_path / "manifest.json") as tmp:
        tmp.write_text("")
        assert runner._STAGING_FILE.fullmatch(tmp.name)
    grid = GeoGrid.from_bounds((500000, 4000000, 500100, 4000100), 10, "EPSG:32633")
    writer = BlockWriter(tmp_path / "r.tif", grid)
    try:
        assert runner._STAGING_DIR.fullmatch(Path(writer._td.name).name)
    finally:
        writer.abort()
    with tempfile.TemporaryDirectory(dir=tmp_path) as td:  # write_raster's COG staging folder
        assert runner._STAGING_DIR.fullmatch(Path(td).name)
    for final in ("manifest.json", "road_graph.gpkg", ".fingerprints.json", ".geofire", ".lock", "latest",
                  "fire.tif.aux.xml", "quicklooks", "tmp", "20261214T051200Z"):
        assert not runner._STAGING_FILE.fullmatch(final) and not runner._STAGING_DIR.fullmatch(final), final


def test_a_killed_runs_staging_files_go_on_the_next_run(tmp_path, aoi_file):
    cmd, out, good, proc = _start_slow_run(tmp_path, aoi_file)
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=60)
    killed = _newest_run(out)
    left = [p for p in killed.rglob("*") if runner._STAGING_FILE.fullmatch(p.name)]
    assert len(left) == 1 and left[0].name.startswith(".slow.") and left[0].suffix == ".gpkg"
    subprocess.run([*cmd, "quick"], check=True)
    assert left[0].parent.is_dir() and not left[0].exists()
    assert (killed / "work/quick.txt").read_text() == "1"  # what the killed run finished stays


def test_only_staging_names_outside_succeeded_runs_are_removed(tmp_path, aoi_file, steps):
    wf, out = _workflow(tmp_path, aoi_file), tmp_path / "out"
    good = runner.run_workflow(wf, out_root=out).run_dir
    dead = out / "20200101T000000Z"
    (dead / "work").mkdir(parents=True)
    (dead / "manifest.json").write_text(json.dumps({"geofire_manifest": 1, "status": "running"}))
    debris = [dead / "work/.road_graph.k2j4_x9q.gpkg", dead / "work/.road_graph.k2j4_x9q.gpkg-journal",
              dead / ".manifest.ab12cd34.json", dead / "rasters/.blk-0a1b2c3d/staging.tif",
              dead / "rasters/tmp9z8y7x6w/staging.tif", out / ".fingerprints.q1w2e3r4.json"]
    kept = [dead / "work/a.txt", dead / "notes.txt", good / "work/.b.ab12cd34.txt", out / ".fingerprints.json"]
    for p in debris + kept:
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text("x")
    os.symlink("20200101T000000Z", out / ".latest.4242")
    steps["in_a"].write_text("A2")
    runner.run_workflow(wf, out_root=out)
    assert [p for p in debris if p.exists()] == [] and not (out / ".latest.4242").is_symlink()
    assert not (dead / "rasters/.blk-0a1b2c3d").exists() and not (dead / "rasters/tmp9z8y7x6w").exists()
    assert all(p.exists() for p in kept)


# ---- 5. errors of the machine ---------------------------------------------------------------------


def _run_cli(tmp_path: Path, aoi_file: Path, capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    code = main(["-q", "run", str(_workflow(tmp_path, aoi_file)), "--out", str(tmp_path / "out")])
    return code, capsys.readouterr().err


def test_a_full_disk_exits_2_with_the_path_and_the_manifest_says_failed(tmp_path, aoi_file, steps, monkeypatch,
                                                                        capsys):
    real_write_text = Path.write_text

    def write_text(self, data, *args, **kwargs):
        if self.name == "b.txt":
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), os.fspath(self))
        return real_write_text(self, data, *args, **kwargs)

    monkeypatch.setattr(Path, "write_text", write_text)
    code, err = _run_cli(tmp_path, aoi_file, capsys)
    assert code == 2, err
    assert "unexpected" not in err and "No space left on device: " in err and "b.txt" in err
    assert "the disk is full" in err and "--out" in err
    manifest = json.loads((_newest_run(tmp_path / "out") / "manifest.json").read_text())
    assert manifest["status"] == "failed"


def test_a_read_only_output_disk_exits_2(tmp_path, aoi_file, steps, monkeypatch, capsys):
    real_mkdir = Path.mkdir

    def mkdir(self, *args, **kwargs):
        if runner._RUN_ID.fullmatch(self.name):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), os.fspath(self))
        return real_mkdir(self, *args, **kwargs)

    monkeypatch.setattr(Path, "mkdir", mkdir)
    code, err = _run_cli(tmp_path, aoi_file, capsys)
    assert code == 2 and "Read-only file system: " in err and os.fspath(tmp_path / "out") in err
    assert "writable disk" in err


def test_an_unreadable_input_exits_2(tmp_path, aoi_file, steps, monkeypatch, capsys):
    if os.geteuid() == 0:  # root reads everything: deny the read instead
        real_read_text = Path.read_text

        def read_text(self, *args, **kwargs):
            if self == steps["in_a"]:
                raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), os.fspath(self))
            return real_read_text(self, *args, **kwargs)

        monkeypatch.setattr(Path, "read_text", read_text)
    else:
        steps["in_a"].chmod(0)
    code, err = _run_cli(tmp_path, aoi_file, capsys)
    assert code == 2 and f"Permission denied: {steps['in_a']}" in err and "ls -l" in err
    assert json.loads((_newest_run(tmp_path / "out") / "manifest.json").read_text())["status"] == "failed"


@pytest.mark.skipif(os.geteuid() == 0, reason="root ignores file permissions")
def test_a_read_only_output_folder_exits_2(tmp_path, aoi_file, steps, capsys):
    out = tmp_path / "out"
    runner.run_workflow(_workflow(tmp_path, aoi_file), out_root=out)
    out.chmod(0o555)
    try:
        code, err = _run_cli(tmp_path, aoi_file, capsys)
    finally:
        out.chmod(0o755)
    assert code == 2 and "Permission denied: " in err


def test_environment_errors_are_found_behind_wrappers_and_without_errno():
    gdal_like = OSError("Attempt to create new tiff file 'x.tif' failed: Permission denied")
    assert "Permission denied" in (_environment_error(gdal_like) or "")
    try:
        try:
            raise OSError(errno.EDQUOT, os.strerror(errno.EDQUOT), "/data/out/x.tif")
        except OSError as exc:
            raise RuntimeError("writing x failed") from exc
    except RuntimeError as wrapped:
        assert "/data/out/x.tif" in (_environment_error(wrapped) or "")
    assert _environment_error(OSError(errno.ENOENT, "No such file or directory", "x")) is None
    assert _environment_error(ValueError("Permission denied")) is None
