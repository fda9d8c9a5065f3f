"""A labelled PNG map of the demo scenario (for the docs and a first look at the inputs)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from geofire.grid import atomic_output
from geofire.synth import world as S


def write_quicklook(path: Path, s2: Any, world: S.World, *, aoi_utm: Any, seed: int) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    R = s2.reflectance
    rgb = np.clip(np.dstack([R["B04"], R["B03"], R["B02"]]) * 3.5, 0, 1)
    up = np.ones((2, 2), dtype="float32")
    swir = np.clip(np.dstack([np.kron(R["B12"], up), np.kron(R["B11"], up), R["B08"]]) / 0.45, 0, 1)
    x0, y0 = S.SCENE_X0, S.SCENE_Y0
    ext = (x0 / 1e3, (x0 + S.SCENE_W) / 1e3, y0 / 1e3, (y0 + S.SCENE_H) / 1e3)
    fig, axes = plt.subplots(1, 2, figsize=(13, 7.2))
    styles = {"secondary": ("#ffd24d", 2.0), "tertiary": ("#ffffff", 1.6), "unclassified": ("#dddddd", 1.3),
              "residential": ("#bbbbbb", 1.0), "service": ("#bbbbbb", 1.0), "track": ("#ff66cc", 1.0)}
    for ax, img, title in ((axes[0], rgb, "Sentinel-2 L2A true colour (B04/B03/B02)"),
                           (axes[1], swir, "SWIR composite (B12/B11/B08)")):
        ax.imshow(img, extent=ext, interpolation="nearest")
        for w in world.roads:
            c = np.asarray(w.coords)
            col, lw = styles.get(w.highway, ("#ffffff", 1.0))
            ax.plot((c[:, 0] + x0) / 1e3, (c[:, 1] + y0) / 1e3, color=col, lw=lw,
                    ls=":" if w.highway == "track" else "-")
        ax.plot(*(np.asarray(aoi_utm.exterior.coords) / 1e3).T, color="#00e5ff", lw=1.2, label="AOI")
        u0, v0, sz = S.UAV_U0 + x0, S.UAV_V0 + y0, S.UAV_SIZE
        ax.plot(np.array([u0, u0 + sz, u0 + sz, u0, u0]) / 1e3, np.array([v0, v0, v0 + sz, v0 + sz, v0]) / 1e3,
                color="#ff9900", lw=1.2, ls="--", label="UAV footprint")
        for i, sh in enumerate(S.shelters(world.roads)):
            ax.plot((sh["uv"][0] + x0) / 1e3, (sh["uv"][1] + y0) / 1e3, "^", color="#33ff33", mec="k", ms=10,
                    label="shelter" if i == 0 else None)
        for i, ev in enumerate(S.evacuees(world.roads)):
            ax.plot((ev["uv"][0] + x0) / 1e3, (ev["uv"][1] + y0) / 1e3, "o", color="#3399ff", mec="k", ms=7,
                    label="evacuees" if i == 0 else None)
        iu, iv = S.ignition_uv()
        ax.plot((iu + x0) / 1e3, (iv + y0) / 1e3, "*", color="red", mec="k", ms=13, label="ignition")
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("easting km (EPSG:32648)")
        ax.set_xlim(ext[0], ext[1])
        ax.set_ylim(ext[2], ext[3])
    axes[0].set_ylabel("northing km")
    ax = axes[1]
    wx, wy = (S.WIND_FROM_DEG + 180) % 360, 0
    ax.annotate("", xy=(ext[0] + 0.7 + 0.5 * math.sin(math.radians(wx)),
                        ext[2] + 0.7 + 0.5 * math.cos(math.radians(wx))),
                xytext=(ext[0] + 0.7, ext[2] + 0.7), arrowprops={"arrowstyle": "->", "color": "white", "lw": 2})
    ax.text(ext[0] + 0.25, ext[2] + 0.25, f"wind from {S.WIND_FROM_DEG:.0f}\u00b0, {S.WIND_SPEED_MPS} m/s",
            color="white", fontsize=8)
    del wy
    axes[0].legend(loc="upper right", fontsize=7, framealpha=0.7)
    fig.suptitle(f"SYNTHETIC geofire demo scenario (seed {seed}) - Jinyun Mountain, Chongqing, "
                 f"{S.SENSING_TIME:%Y-%m-%dT%H:%M:%SZ} - not real data", fontsize=11, color="#b00020")
    fig.tight_layout()
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=72, format="png", metadata={"Software": None})
    plt.close(fig)
    return Path(path)


__all__ = ["write_quicklook"]
