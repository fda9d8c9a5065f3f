"""Runner: caching, --force/--from, manifest, latest, lock, failure safety (with stand-in steps)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from geofire.errors import ConfigError, InputDataError, RunLockedError
from geofire.stages.contract import Step
from geofire.workflow import runner


def _write_workflow(tmp: Path, aoi_file: Path, name: str = "t") -> Path:
    wf = tmp / f"{name}.yaml"
    wf.write_text(f"name: {name}\naoi: {aoi_file}\nreference_time: 2022-08-24T06:00:00Z\n")
    return wf


@pytest.fixture
def fake_steps(tmp_path, monkeypatch):
    """Three steps: a reads in_a; b consumes a's output; c reads in_c only."""
    in_a, in_c = tmp_path / "in_a.txt", tmp_path / "in_c.txt"
    in_a.write_text("A1")
    in_c.write_text("C1")
    calls: list[str] = []

    def step_a(ctx):
        calls.append("a")
        p = ctx.path("work/a.txt")
        p.write_text(in_a.read_text() + "->a")
        return {"a_out": p}

    def step_b(ctx):
        calls.append("b")
        p = ctx.path("work/b.txt")
        p.write_text(ctx.inputs["a_out"].read_text() + "->b")
        return {"b_out": p}

    def step_c(ctx):
        calls.append("c")
        p = ctx.path("rasters/c.txt")
        p.write_text(in_c.read_text() + "->c")
        return {"c_out": p}

    steps = [
        Step("a", step_a, input_files=lambda wf: [in_a], may_produce=("*",)),
        Step("b", step_b, needs=("a_out",), may_produce=("*",)),
        Step("c", step_c, input_files=lambda wf: [in_c], may_produce=("*",)),
    ]
    monkeypatch.setattr(runner, "ALL_STEPS", steps)
    return {"in_a": in_a, "in_c": in_c, "calls": calls}


def _statuses(result):
    return {r.name: r.status for r in result.steps}


def test_second_run_skips_everything(tmp_path, aoi_file, fake_steps):
    wf = _write_workflow(tmp_path, aoi_file)
    out = tmp_path / "out"
    r1 = runner.run_workflow(wf, out_root=out)
    assert _statuses(r1) == {"a": "ran", "b": "ran", "c": "ran"}
    r2 = runner.run_workflow(wf, out_root=out)
    assert _statuses(r2) == {"a": "skipped", "b": "skipped", "c": "skipped"}
    assert fake_steps["calls"] == ["a", "b", "c"]
    # skipped outputs are present in the new run folder, identical
    assert (r2.run_dir / "work/b.txt").read_text() == "A1->a->b"
    manifest = json.loads((r2.run_dir / "manifest.json").read_text())
    assert manifest["status"] == "succeeded"
    assert [s["status"] for s in manifest["steps"]] == ["skipped"] * 3
    assert {"geofire", "gdal", "proj", "torch"} <= set(manifest["versions"])
    assert str(fake_steps["in_a"]) in manifest["inputs"]
    assert manifest["config"]["name"] == "t"
    assert (out / "latest").resolve() == r2.run_dir.resolve()


def test_changed_input_reruns_only_downstream(tmp_path, aoi_file, fake_steps):
    wf = _write_workflow(tmp_path, aoi_file)
    out = tmp_path / "out"
    runner.run_workflow(wf, out_root=out)
    fake_steps["in_a"].write_text("A2")
    r = runner.run_workflow(wf, out_root=out)
    assert _statuses(r) == {"a": "ran", "b": "ran", "c": "skipped"}
    assert (r.run_dir / "work/b.txt").read_text() == "A2->a->b"
    fake_steps["in_c"].write_text("C2")
    r = runner.run_workflow(wf, out_root=out)
    assert _statuses(r) == {"a": "skipped", "b": "skipped", "c": "ran"}


def test_same_content_rewritten_does_not_rerun(tmp_path, aoi_file, fake_steps):
    wf = _write_workflow(tmp_path, aoi_file)
    out = tmp_path / "out"
    runner.run_workflow(wf, out_root=out)
    fake_steps["in_a"].write_text("A1")  # new mtime, same bytes: content fingerprint unchanged
    r = runner.run_workflow(wf, out_root=out)
    assert _statuses(r)["a"] == "skipped"


def test_force_and_from(tmp_path, aoi_file, fake_steps):
    wf = _write_workflow(tmp_path, aoi_file)
    out = tmp_path / "out"
    runner.run_workflow(wf, out_root=out)
    r = runner.run_workflow(wf, out_root=out, force=True)
    assert set(_statuses(r).values()) == {"ran"}
    r = runner.run_workflow(wf, out_root=out, from_step="b")
    assert _statuses(r) == {"a": "skipped", "b": "ran", "c": "ran"}
    with pytest.raises(ConfigError, match="no such step"):
        runner.run_workflow(wf, out_root=out, from_step="nope")


def test_failed_step_keeps_latest(tmp_path, aoi_file, fake_steps, monkeypatch):
    wf = _write_workflow(tmp_path, aoi_file)
    out = tmp_path / "out"
    good = runner.run_workflow(wf, out_root=out)

    def broken(ctx):
        raise InputDataError("scene.tif: cannot read")

    steps = list(runner.ALL_STEPS)
    steps[1] = Step("b", broken, needs=("a_out",), may_produce=("*",))
    monkeypatch.setattr(runner, "ALL_STEPS", steps)
    fake_steps["in_a"].write_text("A3")
    with pytest.raises(InputDataError, match="cannot read"):
        runner.run_workflow(wf, out_root=out)
    assert (out / "latest").resolve() == good.run_dir.resolve()
    failed_runs = [d for d in out.iterdir() if d.is_dir() and not d.is_symlink() and d != good.run_dir]
    assert len(failed_runs) == 1
    m = json.loads((failed_runs[0] / "manifest.json").read_text())
    assert m["status"] == "failed"
    assert [(s["name"], s["status"]) for s in m["steps"]] == [("a", "ran"), ("b", "failed")]
    # the good run's files are untouched
    assert (good.run_dir / "work/b.txt").read_text() == "A1->a->b"


def test_missing_needed_input_is_a_config_error(tmp_path, aoi_file, monkeypatch):
    monkeypatch.setattr(runner, "ALL_STEPS", [Step("b", lambda ctx: {}, needs=("road_graph",), may_produce=("*",))])
    with pytest.raises(ConfigError, match="step 'b' needs 'road_graph'"):
        runner.run_workflow(_write_workflow(tmp_path, aoi_file), out_root=tmp_path / "o")


def test_lock_blocks_second_run(tmp_path, aoi_file, fake_steps):
    out = tmp_path / "out"
    with runner._run_lock(out, "t"):
        with pytest.raises(RunLockedError, match="another run"):
            runner.run_workflow(_write_workflow(tmp_path, aoi_file), out_root=out)
    runner.run_workflow(_write_workflow(tmp_path, aoi_file), out_root=out)  # lock released


_SLOW_SCRIPT = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    from geofire.workflow import runner
    from geofire.stages.contract import Step

    def slow(ctx):
        p = ctx.path("work/slow.txt")
        Path(sys.argv[3]).write_text("started")
        time.sleep(60)
        p.write_text("done")
        return {"slow": p}

    def quick(ctx):
        p = ctx.path("work/quick.txt"); p.write_text(sys.argv[4]); return {"quick": p}

    runner.ALL_STEPS = [Step("quick", quick, may_produce=("*",))]
    if sys.argv[4] == "2":
        runner.ALL_STEPS.append(Step("slow", slow, may_produce=("*",)))
    runner.run_workflow(sys.argv[1], out_root=sys.argv[2])
""")


def test_kill_mid_run_leaves_latest_on_previous_good_run(tmp_path, aoi_file):
    script = tmp_path / "slow.py"
    script.write_text(_SLOW_SCRIPT)
    wf, out, flag = _write_workflow(tmp_path, aoi_file), tmp_path / "out", tmp_path / "started"
    subprocess.run([sys.executable, str(script), str(wf), str(out), str(flag), "1"], check=True)
    good = (out / "latest").resolve()
    proc = subprocess.Popen([sys.executable, str(script), str(wf), str(out), str(flag), "2"])
    deadline = time.time() + 60
    while not flag.exists() and time.time() < deadline:
        time.sleep(0.1)
    assert flag.exists(), "the slow step never started"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert (out / "latest").resolve() == good
    assert (good / "work/quick.txt").read_text() == "1"
    # the lock died with the process: a new run works
    subprocess.run([sys.executable, str(script), str(wf), str(out), str(flag), "1"], check=True)


def test_cache_key_covers_only_inputs_the_step_read(tmp_path, aoi_file, monkeypatch):
    """A step declaring an optional input it did not read is not rerun when that input changes
    (the watch case: a new pass changes s2_stack; a road graph built without it is reused)."""
    src = tmp_path / "src.txt"
    src.write_text("pass-1")
    calls: list[str] = []

    def producer(ctx):
        p = ctx.path("work/s2.txt")
        p.write_text(src.read_text())
        return {"s2_stack": p}

    def consumer(ctx):
        calls.append("consumer")
        if ctx.config == "use-s2":  # reads the optional input only when configured
            ctx.inputs.get("s2_stack")
        p = ctx.path("work/graph.txt")
        p.write_text("graph")
        return {"road_graph": p}

    monkeypatch.setattr(runner, "ALL_STEPS", [
        Step("producer", producer, input_files=lambda wf: [src], may_produce=("*",)),
        Step("consumer", consumer, section="description", optional=("s2_stack",), may_produce=("*",)),
    ])
    wf = _write_workflow(tmp_path, aoi_file)
    out = tmp_path / "out"
    runner.run_workflow(wf, out_root=out)
    src.write_text("pass-2")
    r = runner.run_workflow(wf, out_root=out)
    assert _statuses(r) == {"producer": "ran", "consumer": "skipped"}
    assert json.loads(r.manifest_path.read_text())["steps"][1]["used_inputs"] == []
    # when the step does read it, a change reruns it
    wf.write_text(wf.read_text() + "description: use-s2\n")
    runner.run_workflow(wf, out_root=out)
    src.write_text("pass-3")
    r = runner.run_workflow(wf, out_root=out)
    assert _statuses(r) == {"producer": "ran", "consumer": "ran"}


def test_output_modified_after_the_step_is_not_reused(tmp_path, aoi_file, fake_steps):
    wf = _write_workflow(tmp_path, aoi_file)
    out = tmp_path / "out"
    r1 = runner.run_workflow(wf, out_root=out)
    (r1.run_dir / "work/a.txt").write_text("tampered")  # e.g. a later step rewrote it in place
    r2 = runner.run_workflow(wf, out_root=out)
    assert _statuses(r2)["a"] == "ran"
    assert (r2.run_dir / "work/a.txt").read_text() == "A1->a"
