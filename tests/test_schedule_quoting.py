"""`geofire schedule`: the cron line and the systemd unit carry any path exactly, or refuse it."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from geofire.cli import watch as watch_commands
from geofire.errors import ConfigError

NAMES = [
    "a b", "it's", 'say "hi"', "100%", "%", "50%off%%", "$HOME", "${PATH}", "$$", "a;b", ";", "`id`", "$(id)",
    "ünïcødé ✓ 火", "back\\slash", "back\\%pct", "trailing\\", "-dash", "*glob?[x]", "~tilde", "a&b|c>d<e",
    "#hash", "'", '"', "  lead", "x\\'y\"z", "tab-less \\n", "!bang", "{a,b}",
]

# Stand-in for the geofire command: prints its argv (script path first, JSON) to stdout.
ECHO_ARGV = "import json, sys; print(json.dumps(sys.argv))"


def cron_command(line: str) -> str:
    """What cron hands to /bin/sh for a crontab ``line`` (vixie/cronie, crontab(5)): the five
    time fields dropped, ``\\%`` -> ``%``; an unescaped ``%`` would end the command."""
    cmd = line.split(" ", 5)[5]
    out: list[str] = []
    escaped = False
    for ch in cmd:
        if escaped:
            if ch == "%":
                out[-1] = "%"
            else:
                out.append(ch)
            escaped = False
        elif ch == "\\":
            out.append(ch)
            escaped = True
        else:
            assert ch != "%", f"unescaped % in the cron command: {cmd!r}"
            out.append(ch)
    return "".join(out)


def systemd_exec_argv(value: str) -> list[str]:
    """An ``ExecStart=`` value unquoted per systemd.syntax(7), then ``%%`` -> ``%`` (specifiers,
    systemd.unit(5)) and ``$$`` -> ``$`` (variables, systemd.service(5)); anything else that
    systemd would expand or treat specially fails the test."""
    assert value[0] not in "-@:+!", "a prefix character would change how systemd runs the command"
    words: list[str] = []
    i = 0
    while i < len(value):
        if value[i] == " ":
            i += 1
            continue
        assert not (value[i] == ";" and (i + 1 == len(value) or value[i + 1] == " ")), "a lone ; splits commands"
        if value[i] in "\"'":
            quote, i, word = value[i], i + 1, []
            while value[i] != quote:
                if value[i] == "\\":
                    assert value[i + 1] in "\\\"'", f"unexpected C escape in {value!r}"
                    i += 1
                word.append(value[i])
                i += 1
            i += 1
            assert i == len(value) or value[i] == " ", "text right after a closing quote"
            text = "".join(word)
        else:
            j = value.find(" ", i)
            j = len(value) if j < 0 else j
            text = value[i:j]
            assert "\\" not in text and '"' not in text and "'" not in text, text
            i = j
        words.append(_unexpand(_unexpand(text, "%"), "$"))
    return words


def _unexpand(text: str, mark: str) -> str:
    out, i = [], 0
    while i < len(text):
        if text[i] == mark:
            assert text[i + 1: i + 2] == mark, f"{mark}{text[i + 1: i + 2]} would be expanded in {text!r}"
            i += 1
        out.append(text[i])
        i += 1
    return "".join(out)


def _expected(script: Path, wfs: list[Path], state: Path, outputs: Path, inbox: Path) -> list[str]:
    return [str(script), "watch", "--once", "--state", str(state), "--outputs", str(outputs),
            "--inbox", str(inbox), *map(str, wfs)]


@pytest.fixture
def weird(tmp_path, monkeypatch):
    work = tmp_path / "work dir 100% $x `y` 'q'"
    work.mkdir()
    wfs = [work / f"{n}.yaml" for n in NAMES]
    script = work / "fake geofire %s $1.py"
    script.write_text(ECHO_ARGV)
    monkeypatch.setattr(watch_commands, "_geofire_command", lambda: [sys.executable, str(script)])
    return {"work": work, "wfs": wfs, "script": script, "state": work / "st%ate $.sqlite",
            "outputs": work / "out;puts", "inbox": work / "in\\box"}


@pytest.mark.parametrize("shell", ["bash", "sh"])
def test_cron_line_gives_back_the_argv(weird, shell):
    if shutil.which(shell) is None:
        pytest.skip(f"no {shell}")
    w = weird
    log_file = w["work"] / "lo%g dir" / "wa$tch.log"
    line = watch_commands.cron_line(w["wfs"], every_min=15, workdir=w["work"], state=w["state"],
                                    outputs=w["outputs"], logfile=log_file, extra=["--inbox", str(w["inbox"])])
    assert "\n" not in line and line.startswith("*/15 * * * * ")
    r = subprocess.run([shell, "-c", cron_command(line)], cwd="/", capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    argv = json.loads(log_file.read_text())
    assert argv == _expected(w["script"], w["wfs"], w["state"], w["outputs"], w["inbox"])


def test_systemd_exec_start_gives_back_the_argv(weird):
    w = weird
    service, _ = watch_commands.systemd_units(w["wfs"], every_min=15, workdir=w["work"], state=w["state"],
                                              outputs=w["outputs"], extra=["--inbox", str(w["inbox"])])
    lines = service.splitlines()
    exec_start = next(ln for ln in lines if ln.startswith("ExecStart="))[len("ExecStart="):]
    assert systemd_exec_argv(exec_start) == [sys.executable, *_expected(w["script"], w["wfs"], w["state"],
                                                                         w["outputs"], w["inbox"])]
    workdir = next(ln for ln in lines if ln.startswith("WorkingDirectory="))[len("WorkingDirectory="):]
    assert _unexpand(workdir, "%") == str(w["work"])


def test_plain_paths_stay_readable(tmp_path, monkeypatch):
    monkeypatch.setattr(watch_commands, "_geofire_command", lambda: ["/usr/bin/geofire"])
    wf = tmp_path / "fire.yaml"
    service, _ = watch_commands.systemd_units([wf], every_min=30, workdir=tmp_path)
    assert f"ExecStart=/usr/bin/geofire watch --once {wf}\n" in service
    line = watch_commands.cron_line([wf], every_min=30, workdir=tmp_path)
    assert f"&& /usr/bin/geofire watch --once {wf} >> " in line


@pytest.mark.parametrize("bad", ["new\nline", "nul\0byte", "tab\there", "cr\rhere", "esc\x1b[0m", "del\x7f",
                                 "sep\u2028line", "bytes\udcff"])
@pytest.mark.parametrize("where", ["workflow", "workdir", "state", "extra"])
def test_unquotable_paths_are_refused(tmp_path, monkeypatch, bad, where):
    monkeypatch.setattr(watch_commands, "_geofire_command", lambda: ["/usr/bin/geofire"])
    path = tmp_path / f"{bad}.yaml"
    kw = {"workdir": path if where == "workdir" else tmp_path, "state": path if where == "state" else None,
          "extra": ["--inbox", str(path)] if where == "extra" else None}
    wfs = [path if where == "workflow" else tmp_path / "ok.yaml"]
    for fn in (watch_commands.cron_line, watch_commands.systemd_units, watch_commands.schedule_text):
        with pytest.raises(ConfigError) as err:
            fn(wfs, every_min=30, **kw)
        assert repr(str(path)) in str(err.value)


@pytest.mark.parametrize("name", ["trailing\\", "trailing "])
def test_systemd_refuses_a_working_directory_it_would_alter(tmp_path, name):
    with pytest.raises(ConfigError, match="systemd"):
        watch_commands.systemd_units([tmp_path / "a.yaml"], every_min=30, workdir=tmp_path / name)


def test_schedule_command_refuses_a_newline_path(tmp_path, monkeypatch, capsys):
    from geofire import cli

    monkeypatch.chdir(tmp_path)
    wf = tmp_path / "x\n* * * * * rm -rf ~\n.yaml"
    wf.write_text("name: x\n")
    assert cli.main(["schedule", str(wf)]) == 2
    captured = capsys.readouterr()
    assert "cannot carry" in captured.err and "rm -rf" not in captured.out
