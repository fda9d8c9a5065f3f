"""`geofire watch` and `geofire schedule` on the command line."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from test_watch_support import age, calls, load_stand_in, make_safe, stand_in_steps

from geofire import cli
from geofire.workflow import loader, runner
from geofire.workflow.watch import WatchState


def _plain_workflow(tmp_path, aoi_file):
    """A workflow without a watch section: sources come from --inbox."""
    wf = tmp_path / "jinyun.yaml"
    wf.write_text(f"name: jinyun\naoi: {aoi_file}\nreference_time: 2022-08-24T06:00:00Z\n"
                  "satellite:\n  scene: null\n")
    return wf


def test_watch_once_cli(tmp_path, aoi_file, monkeypatch, capsys):
    monkeypatch.setattr(runner, "ALL_STEPS", stand_in_steps(tmp_path / "calls.jsonl"))
    monkeypatch.setattr(loader, "load_workflow", load_stand_in)
    monkeypatch.chdir(tmp_path)
    wf = _plain_workflow(tmp_path, aoi_file)
    inbox = tmp_path / "inbox"
    safe = make_safe(tmp_path / "staging")
    inbox.mkdir()
    age(shutil.move(safe, inbox / safe.name) and inbox / safe.name)
    argv = ["watch", "--once", "--inbox", str(inbox), "--settle", "1", str(wf)]
    assert cli.main(argv) == 0
    out = capsys.readouterr()
    assert "1 new scene(s), 1 run(s) succeeded" in out.out
    assert "event=run_done" in out.err and "workflow=jinyun" in out.err
    # default state and outputs under the working directory
    st = WatchState(tmp_path / "outputs" / "watch.sqlite")
    assert [s["status"] for s in st.scenes("jinyun")] == ["done"]
    st.close()
    assert (tmp_path / "outputs" / "jinyun" / "latest" / "manifest.json").exists()
    assert cli.main(argv) == 0
    assert "0 new scene(s), 0 run(s) succeeded" in capsys.readouterr().out
    assert len(calls(tmp_path / "calls.jsonl")) == 3


def test_watch_cli_errors(tmp_path, aoi_file, monkeypatch, capsys):
    monkeypatch.setattr(loader, "load_workflow", load_stand_in)
    monkeypatch.chdir(tmp_path)
    assert cli.main(["watch", "--once", str(tmp_path / "nope.yaml")]) == 2
    assert "workflow file not found" in capsys.readouterr().err
    wf = _plain_workflow(tmp_path, aoi_file)
    assert cli.main(["watch", "--once", "--inbox", str(tmp_path / "missing"), str(wf)]) == 2
    assert "--inbox" in capsys.readouterr().err
    # no sources at all: the workflow error is reported, exit 2
    assert cli.main(["watch", "--once", str(wf)]) == 2
    assert "no scene sources" in capsys.readouterr().err


def test_schedule_prints_cron_and_systemd(tmp_path, aoi_file, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    wf = _plain_workflow(tmp_path, aoi_file)
    units = tmp_path / "units"
    assert cli.main(["schedule", "--every", "15", "--write", str(units), str(wf)]) == 0
    out = capsys.readouterr().out
    cron = [line for line in out.splitlines() if line and not line.startswith("#") and "watch --once" in line
            and "ExecStart" not in line]
    assert len(cron) == 1
    assert cron[0].startswith(f"*/15 * * * * cd {tmp_path} && ")
    assert f"watch --once {wf}" in cron[0] and cron[0].endswith("outputs/watch.log 2>&1")
    service = (units / "geofire-watch.service").read_text()
    timer = (units / "geofire-watch.timer").read_text()
    assert service in out and timer in out
    assert "Type=oneshot" in service and f"WorkingDirectory={tmp_path}" in service
    exec_start = next(line for line in service.splitlines() if line.startswith("ExecStart="))
    assert exec_start.endswith(f"watch --once {wf}")
    assert "Persistent=true" in timer and "OnCalendar=*-*-* *:00/15:00" in timer
    assert "Unit=geofire-watch.service" in timer and "WantedBy=timers.target" in timer


@pytest.mark.parametrize("every,cron,calendar", [
    (5, "*/5 * * * *", "*-*-* *:00/5:00"), (60, "0 * * * *", "*-*-* 00/1:00:00"),
    (360, "0 */6 * * *", "*-*-* 00/6:00:00")])
def test_schedule_intervals(every, cron, calendar, tmp_path):
    from geofire.cli.watch import cron_line, systemd_units

    wf = tmp_path / "a b.yaml"  # a space: quoted for the shell and for systemd
    line = cron_line([wf], every_min=every, workdir=tmp_path)
    assert line.startswith(cron + " ") and f"'{wf}'" in line
    _, timer = systemd_units([wf], every_min=every, workdir=tmp_path)
    assert f"OnCalendar={calendar}\n" in timer


def test_schedule_rejects_bad_interval(tmp_path, aoi_file, capsys):
    wf = _plain_workflow(tmp_path, aoi_file)
    assert cli.main(["schedule", "--every", "7", str(wf)]) == 2
    assert "divisor of 60" in capsys.readouterr().err


@pytest.mark.parametrize("on_path", [True, False])
def test_schedule_unit_command_runs(tmp_path, aoi_file, monkeypatch, capsys, on_path):
    """The ExecStart a unit carries is a command that exists: run it (one watch round over an
    empty inbox), with and without the ``geofire`` script on PATH."""
    import os
    import shlex
    import shutil
    import subprocess
    import sys

    from geofire.cli import watch as watch_commands

    if on_path:  # the environment's own bin folder, where pip puts the script
        monkeypatch.setenv("PATH", f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}")
        assert shutil.which("geofire") is not None
    else:
        monkeypatch.setattr(shutil, "which", lambda name: None)
    wf = tmp_path / "plain.yaml"
    # watch replaces satellite.scene by each new pass; any existing file stands in for it here
    wf.write_text(f"name: plain\naoi: {aoi_file}\nreference_time: 2022-08-24T06:00:00Z\n"
                  f"satellite:\n  scene: {aoi_file}\n")
    inbox = tmp_path / "inbox"
    inbox.mkdir()
    service, _ = watch_commands.systemd_units([wf], every_min=30, workdir=tmp_path,
                                              state=tmp_path / "watch.sqlite", outputs=tmp_path / "outputs",
                                              extra=["--inbox", str(inbox)])
    argv = shlex.split(next(ln for ln in service.splitlines() if ln.startswith("ExecStart="))[len("ExecStart="):])
    assert argv[:3] == [sys.executable, "-m", "geofire"] if not on_path else argv[0].endswith("geofire")
    r = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True, timeout=300,
                       env={**os.environ, "PATH": os.environ["PATH"]})
    assert r.returncode == 0, r.stderr
    assert "0 new scene(s)" in r.stdout
