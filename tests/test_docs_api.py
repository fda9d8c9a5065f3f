"""Every Python example in docs/api.md runs as written, in order, from the repository root."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", (ROOT / "docs/api.md").read_text(encoding="utf-8"), flags=re.S)


def test_docs_have_examples():
    assert len(_blocks()) >= 7


@pytest.mark.slow
def test_api_examples_run(tmp_path):
    """One interpreter per block (each example is self-contained); later blocks may read what
    earlier ones wrote, as a reader running them in order would."""
    work = tmp_path / "repo"
    work.mkdir()
    for name in ("aoi", "tests", "workflows"):
        os.symlink(ROOT / name, work / name)
    for i, code in enumerate(_blocks()):
        r = subprocess.run([sys.executable, "-c", code], cwd=work, capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, f"docs/api.md example {i + 1} failed:\n{code}\n{r.stdout}\n{r.stderr}"
        assert r.stdout.strip(), f"example {i + 1} printed nothing"
    shutil.rmtree(work / "api-example", ignore_errors=True)
