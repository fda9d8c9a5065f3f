"""Evacuation benchmark: the traffic simulation (Eclipse SUMO via libsumo) of 1k / 10k / 50k
vehicles on a road-like network of ~10 000 nodes, 6 h simulated, with a spreading fire closing
roads (``evacuation_sumo``) and without (``evacuation_sumo_no_fire``: the traffic alone).

Each case runs in a fresh process (``--case``); its row gives the wall time of
:func:`geofire.evacuation.simulate.simulate` (network build, demand, the stepping loop and the
road-load statistics) and the peak resident memory of the case process and of the simulator's
own process (``peak_rss_mb``: the larger), and the CPU seconds of both (``cpu_s``: on a loaded
machine the wall time moves with the other work, the CPU time much less). Vehicles re-plan every
60 s, or every 300 s in the ``_reroute_300s`` rows. ``--quick``: 1k vehicles on a 2 500-node
network.

The network: ``bench_routing.road_like_graph`` (a jittered grid, 15 % of its streets removed,
highways every 40th row/column at 25 m/s with 2 lanes per direction, local roads at 11 m/s and
tracks at 5 m/s with one lane), shelters at the four corners; vehicles start on random roads
with Rayleigh departures (mean delay 30 min); the fire starts west of the centre and spreads at
30 m/min, every road closing 10 min before it arrives.

    python benchmarks/bench_evacuation.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

#: (grid side, vehicles, with the fire, re-routing period in s)
FULL = ((100, 1_000, True, 60), (100, 10_000, True, 60), (100, 10_000, True, 300), (100, 50_000, True, 300),
        (100, 1_000, False, 60), (100, 10_000, False, 300))
QUICK = ((50, 1_000, True, 60),)
#: A case still running after this long is stopped and reported so, s.
CASE_LIMIT_S = 900.0


def _network(side: int, fire: bool = True):
    """The simulator network, its shelters and the links vehicles start on (roads never close
    without the fire)."""
    from bench_routing import road_like_graph

    from geofire.evacuation.simulate import SimLink, SimNetwork, SinkSpec

    u, v, length, speed, x, y = road_like_graph(side, seed=0)
    cx, cy = x.min() + 0.35 * np.ptp(x), y.min() + 0.5 * np.ptp(y)
    mx, my = (x[u] + x[v]) / 2, (y[u] + y[v]) / 2
    burn = np.hypot(mx - cx, my - cy) / (30.0 / 60.0) if fire else np.full(u.size, np.inf)  # 30 m/min, s
    used = np.unique(np.concatenate([u, v]))
    nodes = {f"n{i}": (float(x[i]), float(y[i])) for i in used}
    links = tuple(SimLink(f"e{k}", f"n{u[k]}", f"n{v[k]}", float(length[k]), float(speed[k]),
                          2 if speed[k] > 20 else 1, (), float(burn[k] - 600.0), float(burn[k]))
                  for k in range(u.size))
    corners = [int(np.argmin(np.hypot(x - px, y - py))) for px, py in
               ((x.min(), y.min()), (x.max(), y.min()), (x.min(), y.max()), (x.max(), y.max()))]
    sinks = [SinkSpec(f"s{i}", f"n{c}") for i, c in enumerate(corners)]
    shelter_nodes = {f"n{c}" for c in corners}
    origins = [ln.id for ln in links if ln.v not in shelter_nodes]
    return SimNetwork(nodes, links), sinks, origins


def _name(fire: bool, period_s: float) -> str:
    base = "evacuation_sumo" if fire else "evacuation_sumo_no_fire"
    return base + (f"_reroute_{period_s:g}s" if period_s != 60 else "")


def run_case(side: int, vehicles: int, fire: bool = True, period_s: float = 60.0) -> dict:
    """One case in this process: build, simulate, measure."""
    from geofire.evacuation.departure import departure_delays
    from geofire.evacuation.simulate import TrafficParams, Trip, simulate

    net, sinks, origins = _network(side, fire)
    rng = np.random.default_rng(1)
    start = rng.choice(len(origins), vehicles)
    delays = rng.permutation(departure_delays("rayleigh", vehicles, 30 * 60.0))
    trips = [Trip(f"v{i}", "z", origins[int(k)], float(d)) for i, (k, d) in enumerate(zip(start, delays, strict=True))]
    t0 = time.perf_counter()
    res = simulate(net, trips, sinks, TrafficParams(end_s=6 * 3600.0, reroute_period_s=period_s))
    wall = time.perf_counter() - t0
    own, sim = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    kb_self, kb_child = own.ru_maxrss, sim.ru_maxrss
    # CPU seconds of this process and the simulator's (and netconvert): on a loaded machine the
    # wall time moves with the other work, the CPU time much less
    cpu = own.ru_utime + own.ru_stime + sim.ru_utime + sim.ru_stime
    c = res.counts
    name = _name(fire, period_s)
    return {"name": name, "size": f"{len(net.nodes)} nodes, {len(net.links)} roads, {vehicles} vehicles",
            "geofire_s": wall, "baseline": "target 120 s (10k vehicles)" if vehicles == 10_000 else None,
            "baseline_s": 120.0 if vehicles == 10_000 else None,
            "ratio": 120.0 / wall if vehicles == 10_000 else None,
            "peak_rss_mb": max(kb_self, kb_child) / 1024.0, "main_rss_mb": kb_self / 1024.0,
            "sumo_rss_mb": kb_child / 1024.0, "cpu_s": cpu, "simulated_h": 6.0,
            "note": f"safe {c['safe']}, caught {c['caught']}, travelling {c['travelling']}, held {res.held}, "
                    f"closed roads {res.closed_links}"}


def cases(quick: bool) -> list[dict]:
    """Every case, each in a fresh Python process."""
    rows = []
    for side, n, fire, period in QUICK if quick else FULL:
        cmd = [sys.executable, str(Path(__file__).resolve()), "--case", str(side), str(n), str(int(fire)), str(period)]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
        try:
            stdout, stderr = proc.communicate(timeout=CASE_LIMIT_S)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)  # the case and the simulator's process
            proc.communicate()
            rows.append({"name": _name(fire, period), "size": f"{side * side} nodes, {n} vehicles",
                         "geofire_s": math.nan, "note": f"stopped after {CASE_LIMIT_S:.0f} s"})
            continue
        r = subprocess.CompletedProcess(cmd, proc.returncode, stdout, stderr)
        if r.returncode != 0:
            rows.append({"name": _name(fire, period), "size": f"{side * side} nodes, {n} vehicles",
                         "geofire_s": math.nan, "note": f"failed: {r.stderr.strip().splitlines()[-1][-300:]}"})
            continue
        rows.append(json.loads(r.stdout.strip().splitlines()[-1]))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--case", nargs=4, type=int, metavar=("SIDE", "VEHICLES", "FIRE", "PERIOD"),
                    help="run one case here (PERIOD: re-routing period, s)")
    args = ap.parse_args()
    if args.case:
        side, n, fire, period = args.case
        print(json.dumps(run_case(side, n, bool(fire), float(period))))
        return
    for row in cases(args.quick):
        print("  ".join(f"{k}={row.get(k)}" for k in ("name", "size", "geofire_s", "cpu_s", "peak_rss_mb", "note")),
              flush=True)


if __name__ == "__main__":
    main()
