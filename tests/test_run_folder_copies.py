"""Reused step outputs are cloned (reflink) or copied into the new run folder, never shared:
no file of one run folder is the same inode as a file of another, and editing ``latest/...``
in place (a GeoPackage edited in QGIS, a tile rewritten) never changes the previous run."""

from __future__ import annotations

import errno
import os
import sqlite3
from pathlib import Path

import pytest

from geofire.stages.contract import Step
from geofire.workflow import runner


def _gpkg_step(ctx):
    """A SQLite file (a GeoPackage is one) and a folder of tiles."""
    db = ctx.path("work/road_graph.gpkg")
    with sqlite3.connect(db) as con:
        con.execute("CREATE TABLE road_edges (id INTEGER PRIMARY KEY, name TEXT)")
        con.executemany("INSERT INTO road_edges (name) VALUES (?)", [("main road",), ("track",)])
    con.close()
    tiles = ctx.path("work/tiles")
    tiles.mkdir(parents=True, exist_ok=True)
    for i in range(3):
        (tiles / f"t{i}.bin").write_bytes(bytes([i]) * 5000)
    (tiles / "sub").mkdir(exist_ok=True)
    (tiles / "sub" / "deep.txt").write_text("deep")
    return {"road_graph": db, "tiles": tiles}


@pytest.fixture
def workflow(tmp_path, aoi_file, monkeypatch):
    monkeypatch.setattr(runner, "ALL_STEPS", [Step("roads", _gpkg_step, may_produce=("*",))])
    wf = tmp_path / "t.yaml"
    wf.write_text(f"name: t\naoi: {aoi_file}\nreference_time: 2022-08-24T06:00:00Z\n")
    return wf


def _files(run_dir: Path) -> dict[str, os.stat_result]:
    return {p.relative_to(run_dir).as_posix(): p.stat() for p in run_dir.rglob("*") if p.is_file()}


def _names(db: Path) -> list[str]:
    con = sqlite3.connect(db)
    try:
        return [r[0] for r in con.execute("SELECT name FROM road_edges ORDER BY id")]
    finally:
        con.close()


def test_no_run_folder_shares_an_inode_with_another(tmp_path, workflow):
    out = tmp_path / "out"
    runs = [runner.run_workflow(workflow, out_root=out) for _ in range(3)]
    assert [s.status for s in runs[2].steps] == ["skipped"]
    seen: dict[tuple[int, int], str] = {}
    for r in runs:
        files = _files(r.run_dir)
        assert {"work/road_graph.gpkg", "work/tiles/t0.bin", "work/tiles/sub/deep.txt"} <= set(files)
        for rel, st in files.items():
            key = (st.st_dev, st.st_ino)
            assert key not in seen, f"{r.run_id}/{rel} is the same file as {seen.get(key)}"
            assert st.st_nlink == 1, rel  # no hard link anywhere
            seen[key] = f"{r.run_id}/{rel}"
    for rel in ("work/road_graph.gpkg", "work/tiles/t1.bin", "work/tiles/sub/deep.txt"):
        assert (runs[2].run_dir / rel).read_bytes() == (runs[0].run_dir / rel).read_bytes()


def test_editing_latest_in_place_leaves_the_previous_run_alone(tmp_path, workflow):
    out = tmp_path / "out"
    first = runner.run_workflow(workflow, out_root=out)
    second = runner.run_workflow(workflow, out_root=out)
    assert (out / "latest").resolve() == second.run_dir.resolve()
    # a QGIS edit session: SQLite rewrites pages of the file in place
    con = sqlite3.connect(out / "latest" / "work" / "road_graph.gpkg")
    with con:
        con.execute("UPDATE road_edges SET name = 'closed' WHERE id = 1")
    con.close()
    with open(out / "latest" / "work" / "tiles" / "t0.bin", "r+b") as fh:
        fh.write(b"EDITED")
    assert _names(out / "latest" / "work" / "road_graph.gpkg") == ["closed", "track"]
    assert _names(first.run_dir / "work" / "road_graph.gpkg") == ["main road", "track"]
    assert (first.run_dir / "work" / "tiles" / "t0.bin").read_bytes() == bytes([0]) * 5000


def _can_reflink(folder: Path) -> bool:
    a, b = folder / ".probe_a", folder / ".probe_b"
    a.write_bytes(b"probe")
    try:
        import fcntl

        with open(a, "rb") as fin, open(b, "wb") as fout:
            fcntl.ioctl(fout.fileno(), runner._FICLONE, fin.fileno())
        return True
    except (OSError, ImportError):
        return False
    finally:
        for p in (a, b):
            p.unlink(missing_ok=True)


def test_a_clone_or_copy_is_an_independent_file(tmp_path):
    """Whichever way the runner takes here (clone or copy): edited, the new file leaves its source."""
    src, dst = tmp_path / "src.bin", tmp_path / "dst.bin"
    src.write_bytes(os.urandom(1 << 16))
    before = src.read_bytes()
    runner._clone_file(src, dst)
    assert dst.read_bytes() == before and os.stat(dst).st_ino != os.stat(src).st_ino
    assert os.stat(dst).st_mtime_ns == os.stat(src).st_mtime_ns and os.stat(dst).st_mode == os.stat(src).st_mode
    with open(dst, "r+b") as fh:
        fh.seek(1000)
        fh.write(b"EDITED")
    assert src.read_bytes() == before


def test_a_filesystem_that_clones_gets_a_clone_not_a_copy(tmp_path, monkeypatch):
    """On Btrfs, XFS, bcachefs or ZFS 2.2+ the reflink is used (instant, no extra space)."""
    if not _can_reflink(tmp_path):
        pytest.skip(f"{tmp_path}: this filesystem cannot reflink (errno {errno.EOPNOTSUPP} or alike)")
    src, dst = tmp_path / "src.bin", tmp_path / "dst.bin"
    src.write_bytes(os.urandom(1 << 16))

    def no_copy(*args, **kwargs):
        raise AssertionError("copied although the filesystem clones")

    monkeypatch.setattr(runner.shutil, "copy2", no_copy)
    runner._clone_file(src, dst)
    assert dst.read_bytes() == src.read_bytes() and os.stat(dst).st_ino != os.stat(src).st_ino
