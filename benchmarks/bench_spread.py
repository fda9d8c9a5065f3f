"""Benchmark: fire arrival time on N x N uniform landscapes, 6-hour horizon, geofire vs pyretechnics.

Landscape (both models): fuel GR2, flat, dead moisture 3 %, live herbaceous 30 %, live woody
60 %, 10-m wind 11.5 mph from the south (= 10 mph at 20 ft, ELMFIRE verification case 01:
mid-flame 3.62 mph, BehavePlus head rate 46.15 ft/min = 14.07 m/min), one ignition cell, a
10 km x 10 km domain (cell = 10 km / N). Each run happens in its own subprocess (seconds of
the spread computation only, numba compilation excluded; peak RSS of that process).

Accuracy against the analytic ellipse (head 46.15 ft/min, Anderson 1983 L/B 1.380 from the
rear focus): IoU of the area burned at 6 h, and the median relative arrival-time error over
the cells burned by 6 h (cells > 10 min from ignition).

The peer, pyretechnics (PyPI, pins numpy<2), runs in its own venv
``benchmarks/.venv-pyretechnics``; the script creates it when missing (``python3.11 -m venv``
+ ``pip install pyretechnics``) and skips the peer with a message when that fails.

``--scaling`` times both models on N = 250 ... 1000 (``--sizes`` overrides), fits the exponent of
seconds against burned cells (log-log least squares) and draws ``docs/img/benchmarks/fire_spread.png``.

``--case long`` is the long horizon: the same landscape for 96 h on N = 5000 (``--sizes``
overrides) over a 180 km x 180 km domain (cell = 180 km / N: 36 m at N = 5000). Distances grow
with time, so 96 h on 180 km is the 6 h case on 10 km scaled by 16 in time and 18 in space: the
head runs 81 km north of the ignition (row 0.75 N, 135 km from the northern edge), the rear 15 km
south (45 km from the southern edge), the flanks 35 km either side (90 km from the side edges),
so the fire stays inside and about 16 % of the grid (4.04 M cells at N = 5000) burns. Same rows as
the 6 h case (time, peak RSS = VmHWM of each engine's own process, the ellipse check at 96 h).

Run: ``python benchmarks/bench_spread.py [--quick] [--sizes 2000 5000] [--peer-timeout 1800] [--scaling]
[--case long]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from _scaling import FIGURES, loglog_figure

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
PEER_VENV = HERE / ".venv-pyretechnics"
DOMAIN_M = 10_000.0
HORIZON_MIN = 360.0
LONG_DOMAIN_M = 180_000.0
LONG_HORIZON_MIN = 96 * 60.0
WIND10_MPH = 11.5  # = 10 mph at 20 ft (/1.15)
HEAD_FTMIN = 46.15
M_PER_FT = 0.3048

# peak resident set of the child: VmHWM (ru_maxrss where /proc is missing)
_PEAK_RSS = r"""
def peak_rss_mb():
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
"""
GEOFIRE_CHILD = _PEAK_RSS + r"""
import json, resource, sys, time
import numpy as np
sys.path.insert(0, sys.argv[4])
from geofire.spread.model import SpreadInputs, WindSeries, spread_arrival
from geofire.spread.rothermel import FuelMoisture
n = int(sys.argv[1]); cell = float(sys.argv[2]); out = sys.argv[3]; horizon = float(sys.argv[5])
m = FuelMoisture(0.03, 0.03, 0.03, 0.30, 0.60)
wind = WindSeries.constant(180.0, 11.5 * 0.44704, height="10m")
def run(n, cell, horizon):
    inp = SpreadInputs(np.full((n, n), 102, dtype="int16"), cell, m)
    t0 = np.full((n, n), np.inf); t0[int(n * 0.75), n // 2] = 0.0
    return spread_arrival(inp, wind, t0, max_time_min=horizon)
run(64, 50.0, 360.0)  # compile (numba caches to disk as well)
tic = time.perf_counter(); a = run(n, cell, horizon); sec = time.perf_counter() - tic
peak = peak_rss_mb()  # before the conversion for saving
np.save(out, np.where(np.isfinite(a), a, np.nan).astype("float32"))
print(json.dumps({"seconds": sec, "peak_rss_mb": peak}))
"""

PEER_CHILD = _PEAK_RSS + r"""
import json, resource, sys, time
import numpy as np
from pyretechnics.space_time_cube import SpaceTimeCube
from pyretechnics.eulerian_level_set import SpreadState, spread_fire_with_phi_field
n = int(sys.argv[1]); cell = float(sys.argv[2]); out = sys.argv[3]; horizon = float(sys.argv[5])
def run(n, cell, horizon):
    shape = (1, n, n)  # one band over the whole horizon
    c = lambda v: SpaceTimeCube(shape, v)
    cubes = {"slope": c(0.0), "aspect": c(0.0), "fuel_model": c(102), "canopy_cover": c(0.0),
             "canopy_height": c(0.0), "canopy_base_height": c(0.0), "canopy_bulk_density": c(0.0),
             "wind_speed_10m": c(11.5 * 1.609344), "upwind_direction": c(180.0),
             "fuel_moisture_dead_1hr": c(0.03), "fuel_moisture_dead_10hr": c(0.03),
             "fuel_moisture_dead_100hr": c(0.03), "fuel_moisture_live_herbaceous": c(0.30),
             "fuel_moisture_live_woody": c(0.60), "foliar_moisture": c(0.9)}
    # pyretechnics' row 0 is the southern edge: ignite the mirrored row, flip the result north-up
    state = SpreadState(shape).ignite_cell((n - 1 - int(n * 0.75), n // 2))
    res = spread_fire_with_phi_field(cubes, state, (horizon, cell, cell), 0.0, horizon,
                                     surface_lw_ratio_model="behave")
    bm = res["spread_state"].get_burned_matrices(["time_of_arrival"])
    full = np.full((n, n), np.nan, dtype="float32")
    y0, x0 = bm["lower_left_corner"]
    toa = np.asarray(bm["clipped_matrices"]["time_of_arrival"])
    full[y0:y0 + toa.shape[0], x0:x0 + toa.shape[1]] = toa
    return np.flipud(full)
run(64, 50.0, 360.0)
tic = time.perf_counter(); a = np.asarray(run(n, cell, horizon)); sec = time.perf_counter() - tic
np.save(out, a.astype("float32"))
print(json.dumps({"seconds": sec, "peak_rss_mb": peak_rss_mb()}))
"""


def _lb_anderson(u_mph: float) -> float:
    return min(8.0, 0.936 * math.exp(0.1147 * u_mph) + 0.461 * math.exp(-0.0692 * u_mph) - 0.397)


def analytic_arrival(n: int, cell: float, *, head_deg: float = 0.0) -> np.ndarray:
    """Exact arrival (min) for a point ignition: T = (|x| - e x.h) / (R_head (1 - e))."""
    ros = HEAD_FTMIN * M_PER_FT
    lb = _lb_anderson(3.62)
    e = math.sqrt(1 - 1 / lb**2)
    rr, cc = np.ogrid[0:n, 0:n]  # broadcast: one (n, n) array per step, not two index grids
    x = (cc - n // 2) * cell
    y = -(rr - int(n * 0.75)) * cell
    h = math.radians(head_deg)
    along = x * math.sin(h) + y * math.cos(h)
    return ((np.hypot(x, y) - e * along) / (ros * (1 - e))).astype("float32")


def accuracy(a: np.ndarray, n: int, cell: float, horizon: float = HORIZON_MIN) -> dict:
    """IoU of the area burned by ``horizon`` (min) and median relative arrival error vs the
    analytic ellipse (north-up rasters; the head direction is detected as a check)."""
    burnt = np.isfinite(a) & (a <= horizon)
    if not burnt.any():
        return {"iou": 0.0, "median_rel_err": float("nan"), "head_m_per_min": 0.0}
    rows = np.nonzero(burnt)[0]
    r0 = int(n * 0.75)
    head_deg = 0.0 if (r0 - rows.min()) >= (rows.max() - r0) else 180.0
    ex = analytic_arrival(n, cell, head_deg=head_deg)
    ref = ex <= horizon
    inter = np.logical_and(burnt, ref).sum()
    union = np.logical_or(burnt, ref).sum()
    m = burnt & (ex > 10.0)
    rel = np.abs(a[m] - ex[m]) / ex[m]
    head_run = max(r0 - rows.min(), rows.max() - r0) * cell
    return {"iou": float(inter / union), "median_rel_err": float(np.median(rel)),
            "p95_rel_err": float(np.percentile(rel, 95)), "head_m_per_min": head_run / horizon}


def ensure_peer_venv() -> Path | None:
    """The pyretechnics venv's python, creating it when missing; None (with a message) if impossible."""
    py = PEER_VENV / "bin" / "python"
    if py.exists():
        return py
    base = shutil.which("python3.11") or (sys.executable if sys.version_info[:2] == (3, 11) else None)
    if base is None:
        print("pyretechnics skipped: it needs Python 3.11 (python3.11 not found)", file=sys.stderr)
        return None
    try:
        subprocess.run([base, "-m", "venv", str(PEER_VENV)], check=True)
        subprocess.run([str(py), "-m", "pip", "install", "-q", "pyretechnics"], check=True, timeout=1800)
        return py
    except (subprocess.SubprocessError, OSError) as exc:
        print(f"pyretechnics skipped: cannot create {PEER_VENV} ({exc})", file=sys.stderr)
        return None


def _child(python: str, code: str, n: int, cell: float, timeout: float,
           horizon: float = HORIZON_MIN) -> tuple[dict | None, np.ndarray | None, str]:
    with tempfile.TemporaryDirectory() as td:
        out = os.path.join(td, "arrival.npy")
        env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
        try:
            p = subprocess.run(["nice", "-n", "10", python, "-c", code, str(n), str(cell), out, str(REPO),
                                str(horizon)],
                               capture_output=True, text=True, timeout=timeout, env=env)
        except subprocess.TimeoutExpired:
            return None, None, f"timeout after {timeout:.0f} s"
        if p.returncode != 0:
            return None, None, p.stderr.strip().splitlines()[-1] if p.stderr.strip() else f"exit {p.returncode}"
        info = json.loads(p.stdout.strip().splitlines()[-1])
        return info, np.load(out), ""


def cases(quick: bool, sizes: list[int] | None = None, peer_timeout: float = 1800.0) -> list[dict]:
    sizes = sizes or ([500] if quick else [2000, 5000])
    peer_py = ensure_peer_venv()
    rows = []
    for n in sizes:
        cell = DOMAIN_M / n
        g, ga, gerr = _child(sys.executable, GEOFIRE_CHILD, n, cell, timeout=3600)
        if g is None:
            raise RuntimeError(f"geofire case {n}x{n} failed: {gerr}")
        row = {"name": "fire_arrival_6h_uniform_GR2", "size": f"{n}x{n} ({cell:g} m)",
               "geofire_s": round(g["seconds"], 3), "peak_rss_mb": round(g["peak_rss_mb"], 1),
               "baseline": "pyretechnics", "baseline_s": None, "ratio": None}
        acc = accuracy(ga, n, cell)
        row.update({f"geofire_{k}": round(v, 4) for k, v in acc.items()})
        if peer_py is not None:
            b, ba, berr = _child(str(peer_py), PEER_CHILD, n, cell, timeout=peer_timeout)
            if b is None:
                row["baseline_note"] = f"pyretechnics: {berr}"
            else:
                row["baseline_s"] = round(b["seconds"], 3)
                row["baseline_peak_rss_mb"] = round(b["peak_rss_mb"], 1)
                row["ratio"] = round(b["seconds"] / g["seconds"], 2)
                row.update({f"baseline_{k}": round(v, 4) for k, v in accuracy(ba, n, cell).items()})
        else:
            row["baseline_note"] = "pyretechnics not installed"
        rows.append(row)
    return rows


def long_case(sizes: list[int], peer_timeout: float) -> list[dict]:
    """The 96-h horizon on a 180 km domain (cell 180 km / N): time, VmHWM and ellipse check of
    both engines, one subprocess each, geofire first (see the module docstring)."""
    peer_py = ensure_peer_venv()
    models = [("geofire", sys.executable, GEOFIRE_CHILD)] + ([("pyretechnics", str(peer_py), PEER_CHILD)]
                                                             if peer_py is not None else [])
    rows = []
    for n in sizes:
        cell = LONG_DOMAIN_M / n
        row: dict = {"name": "fire_arrival_96h_uniform_GR2", "size": f"{n}x{n} ({cell:g} m)",
                     "grid_cells": n * n, "baseline": "pyretechnics", "baseline_s": None, "ratio": None}
        for name, python, code in models:
            key = "geofire" if name == "geofire" else "baseline"
            info, arrival, err = _child(python, code, n, cell, timeout=peer_timeout, horizon=LONG_HORIZON_MIN)
            if info is None or arrival is None:
                if name == "geofire":
                    raise RuntimeError(f"geofire case {n}x{n} failed: {err}")
                row["baseline_note"] = f"pyretechnics: {err}"
                print(f"pyretechnics {n}x{n} skipped: {err}", flush=True)
                continue
            burned = int((np.isfinite(arrival) & (arrival <= LONG_HORIZON_MIN)).sum())
            row.update({f"{key}_s": round(info["seconds"], 3), f"{key}_peak_rss_mb": round(info["peak_rss_mb"], 1),
                        f"{key}_burned_cells": burned})
            row.update({f"{key}_{k}": round(v, 4) for k, v in accuracy(arrival, n, cell, LONG_HORIZON_MIN).items()})
            del arrival
            print(json.dumps({"model": name, "n": n, **{k: v for k, v in row.items() if k.startswith(key)}}),
                  flush=True)
        if row["baseline_s"] is not None:
            row["ratio"] = round(row["baseline_s"] / row["geofire_s"], 2)
        rows.append(row)
    return rows


def scaling(sizes: list[int], peer_timeout: float, figure: Path) -> list[dict]:
    """Seconds of each model per grid size against the cells burned by 6 h; writes the log-log figure."""
    peer_py = ensure_peer_venv()
    models = [("geofire", sys.executable, GEOFIRE_CHILD)] + ([("pyretechnics", str(peer_py), PEER_CHILD)]
                                                             if peer_py is not None else [])
    rows = []
    series: dict[str, tuple[list[float], list[float]]] = {name: ([], []) for name, _, _ in models}
    for n in sizes:
        cell = DOMAIN_M / n
        for name, python, code in models:
            info, arrival, err = _child(python, code, n, cell, timeout=peer_timeout)
            if info is None or arrival is None:
                print(f"{name} {n}x{n} skipped: {err}", flush=True)
                continue
            burned = int((np.isfinite(arrival) & (arrival <= HORIZON_MIN)).sum())
            rows.append({"model": name, "n": n, "grid_cells": n * n, "burned_cells": burned,
                         "seconds": round(info["seconds"], 4), "peak_rss_mb": round(info["peak_rss_mb"], 1)})
            series[name][0].append(burned)
            series[name][1].append(info["seconds"])
            print(json.dumps(rows[-1]), flush=True)
    loglog_figure(figure, series, xlabel="cells burned by 6 h",
                  title="Fire spread, 6 h, uniform GR2, 10 km domain, one thread")
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one 500x500 case")
    ap.add_argument("--sizes", type=int, nargs="*", help="grid sizes N (N x N)")
    ap.add_argument("--peer-timeout", type=float, default=1800.0, help="seconds allowed to pyretechnics per case")
    ap.add_argument("--json", help="write the rows to this file")
    ap.add_argument("--scaling", action="store_true",
                    help="seconds vs burned cells for both models; writes the figure and stops")
    ap.add_argument("--figure", type=Path, default=FIGURES / "fire_spread.png")
    ap.add_argument("--case", choices=("6h", "long"), default="6h",
                    help="long: 96 h on a 180 km domain, N = 5000 unless --sizes")
    args = ap.parse_args(argv)
    if args.case == "long":
        rows = long_case(args.sizes or [5000], args.peer_timeout)
        for r in rows:
            print(json.dumps(r))
    elif args.scaling:
        rows = scaling(args.sizes or [250, 400, 630, 1000], args.peer_timeout, args.figure)
    else:
        rows = cases(args.quick, args.sizes, args.peer_timeout)
        for r in rows:
            print(json.dumps(r))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
