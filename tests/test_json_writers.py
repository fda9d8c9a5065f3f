"""Hand-written JSON writers replaced by geofire.jsonio.write_json: strict JSON out."""

from __future__ import annotations

import json
import math

import numpy as np

from geofire.fire.products import write_summary


def _strict(text: str) -> object:
    def refuse(name: str) -> None:
        raise ValueError(f"not strict JSON: {name}")

    return json.loads(text, parse_constant=refuse)


def test_fire_summary_is_strict_json(tmp_path):
    p = write_summary(tmp_path / "fire_summary.json", {
        "threshold": float("nan"), "area_ha": np.float32(1.5), "n_pixels": np.int64(3), "far": math.inf,
        "bands": ("B04", "B12"), "ok": np.bool_(True)})
    text = p.read_text()
    assert text.endswith("}\n") and text.startswith("{\n  ")  # indented as before
    assert _strict(text) == {"threshold": None, "area_ha": 1.5, "n_pixels": 3, "far": None,
                             "bands": ["B04", "B12"], "ok": True}
