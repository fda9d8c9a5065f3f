"""The pre-fire view of a change detection: which earlier scenes to use, whether each lines up
with the post-fire scene, and a per-pixel composite of the clear ones.

A single pre-fire pass is often cloudy, smoky or cut by the swath edge where it matters. The
composite takes, per pixel, the **latest clear** observation among the candidates (newest
first) and records its date, so a dNBR never differences a cloud and the user can see how old
each pixel's reference is (``rasters/pre_fire_date.tif``).

Mis-registration: differencing two scenes that are offset by more than a pixel turns every
edge (roads, fields, the fire scar itself) into false change. Each candidate's offset to the
post-fire scene is measured by phase correlation (Guizar-Sicairos et al. 2008, "Efficient
subpixel image registration algorithms", Opt. Lett. 33:156; scikit-image's implementation) on
the NIR or SWIR band; a candidate offset by more than :data:`MAX_SHIFT_PX` is left out and said.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import datetime, timedelta
from pathlib import Path

import numpy as np
from rasterio.windows import Window

from geofire.errors import InputDataError
from geofire.grid import GeoGrid, open_raster
from geofire.sentinel2.stack import MASK_CLEAR, MASK_NODATA, MASK_WATER, iter_blocks

__all__ = ["PreFireCandidate", "find_pre_fire", "scenes_beside", "estimate_shift", "measure_alignment",
           "composite_pre_fire", "MAX_SHIFT_PX", "DATE_UNKNOWN", "PreFireComposite", "BlockPick", "first_clear"]

log = logging.getLogger(__name__)

#: ``pre_fire_date`` value of a pixel taken from a scene without a known date (0 is "none")
DATE_UNKNOWN = 1
#: Largest offset (pixels) between a pre-fire and the post-fire scene that is still differenced.
MAX_SHIFT_PX = 1.0
#: Mask codes that count as a clear view of the ground (water is seen: it is just not vegetation).
_CLEAR = (MASK_CLEAR, MASK_WATER)
_SCENE_SUFFIXES = (".safe", ".zip", ".json", ".tif", ".tiff", ".jp2", ".vrt", ".img", ".bin")


@dataclass(frozen=True)
class PreFireCandidate:
    """One earlier scene that may serve as the pre-fire view.

    Attributes
    ----------
    path
        What the satellite reader opens (a .SAFE, .zip, band folder, GeoTIFF or STAC JSON).
    item_id
        The STAC item inside a catalog ``path`` (None otherwise).
    sensing_time
        When it was sensed (UTC), None when unknown.
    """

    path: Path
    item_id: str | None = None
    sensing_time: datetime | None = None

    @property
    def label(self) -> str:
        """The candidate in words: its file (and item) name."""
        return self.path.name + (f" item {self.item_id}" if self.item_id else "")


def find_pre_fire(scene: Path, spec: str | Path | Sequence[Path], *, post_time: datetime | None,
                  max_age_days: float) -> list[PreFireCandidate]:
    """The pre-fire candidates of a workflow, newest first.

    Parameters
    ----------
    scene
        The post-fire scene as configured.
    spec
        ``"auto"``: the earlier scenes beside ``scene`` (the other items of its STAC catalog, or
        the other scenes of its folder, which is the watch inbox in a watched workflow); a path
        or a list of paths: those scenes.
    post_time
        The post-fire sensing time; candidates at or after it are not pre-fire.
    max_age_days
        ``auto`` only: candidates older than this before ``post_time`` are not used.

    Returns
    -------
    list of PreFireCandidate
        Newest first; scenes without a known time last, in the order given.

    Raises
    ------
    InputDataError
        A scene given by path was sensed at or after the post-fire scene, or ``auto`` found none.
    """
    if isinstance(spec, str) and spec == "auto":
        found = _beside(scene)
        cands = [c for c in found if c.sensing_time is not None and post_time is not None
                 and post_time - timedelta(days=max_age_days) <= c.sensing_time < post_time]
        if not cands:
            where = "its STAC catalog" if scene.suffix.lower() == ".json" else f"its folder {scene.parent}"
            raise InputDataError(
                f"satellite.pre_fire: auto found no scene sensed in the {max_age_days:g} days before the post-fire "
                f"scene ({post_time.isoformat() if post_time else 'time unknown'}) in {where} "
                f"({len(found)} other scene(s) there). Put earlier passes there, list them in satellite.pre_fire, "
                "or raise satellite.pre_fire_max_age_days")
    else:
        paths = [Path(spec)] if isinstance(spec, (str, Path)) else [Path(p) for p in spec]
        cands = [PreFireCandidate(p, None, _time_of(p)) for p in paths]
        late = [c for c in cands if c.sensing_time is not None and post_time is not None
                and c.sensing_time >= post_time]
        if late:
            raise InputDataError(
                "satellite.pre_fire: " + ", ".join(f"{c.label} ({c.sensing_time:%Y-%m-%d %H:%M} UTC)" for c in late)
                + f" was sensed at or after the post-fire scene ({post_time:%Y-%m-%d %H:%M} UTC): a pre-fire "
                "scene must be older. Swap satellite.scene and satellite.pre_fire, or remove it")
    known = sorted((c for c in cands if c.sensing_time is not None),
                   key=lambda c: c.sensing_time or datetime.min, reverse=True)
    return known + [c for c in cands if c.sensing_time is None]


def _time_of(path: Path, item_id: str | None = None) -> datetime | None:
    from geofire.sentinel2.readers import open_source

    try:
        return open_source(path, item_id=item_id).info.sensing_time
    except Exception as exc:  # anything unreadable beside the scene is simply not a candidate
        log.debug("%s: not a pre-fire candidate (%s)", path, exc)
        return None


def _beside(scene: Path) -> list[PreFireCandidate]:
    """Every other scene where ``scene`` came from."""
    if scene.suffix.lower() == ".json":
        import pystac

        doc = json.loads(scene.read_text())
        if doc.get("type") == "Feature":
            return _beside_in_folder(scene)
        cat = pystac.read_file(str(scene))
        items = list(cat.get_items(recursive=True)) if hasattr(cat, "get_items") else []
        return [PreFireCandidate(scene, i.id, i.datetime) for i in items if i.datetime is not None]
    return _beside_in_folder(scene)


def scenes_beside(scene: Path) -> list[Path]:
    """The other entries of ``scene``'s folder that may be scenes (by name; nothing is opened).

    Parameters
    ----------
    scene
        The post-fire scene.

    Returns
    -------
    list of Path
        Sorted; hidden entries and files that cannot be scenes left out.
    """
    if scene.suffix.lower() == ".json" or not scene.parent.is_dir():
        return []
    me = scene.resolve()
    return [e for e in sorted(scene.parent.iterdir())
            if not e.name.startswith(".") and e.resolve() != me and (e.suffix.lower() in _SCENE_SUFFIXES or e.is_dir())]


def _beside_in_folder(scene: Path) -> list[PreFireCandidate]:
    out = []
    for entry in scenes_beside(scene):
        t = _time_of(entry)
        if t is not None:
            out.append(PreFireCandidate(entry, None, t))
    return out


def estimate_shift(reference: np.ndarray, moving: np.ndarray) -> tuple[float, float, float]:
    """Offset of ``moving`` against ``reference`` by phase correlation.

    Parameters
    ----------
    reference, moving
        The same band of two scenes on one grid (NaN = no data), 2-D.

    Returns
    -------
    tuple of float
        (rows, columns, match): the shift in pixels that registers ``moving`` to ``reference``
        (0, 0 when they line up) and 1 minus scikit-image's translation-invariant registration
        error (near 1 for a clean match, near 0 when the images share no structure: the shift
        is then meaningless).
    """
    from skimage.registration import phase_cross_correlation

    ref, mov = (np.asarray(a, dtype="float64") for a in (reference, moving))
    both = np.isfinite(ref) & np.isfinite(mov)
    if both.sum() < 64:
        return 0.0, 0.0, 0.0
    ref = np.where(both, ref, np.nanmedian(ref[both]))
    mov = np.where(both, mov, np.nanmedian(mov[both]))
    # a Hann window keeps the image border from dominating the spectrum
    win = np.outer(np.hanning(ref.shape[0]), np.hanning(ref.shape[1]))
    shift, err, _ = phase_cross_correlation((ref - ref.mean()) * win, (mov - mov.mean()) * win,
                                            upsample_factor=10, normalization=None)
    return float(shift[0]), float(shift[1]), float(max(0.0, 1.0 - err))


def _shift_band(stack: Path, post: Path, size: int = 1024) -> tuple[np.ndarray, np.ndarray]:
    """The same band of two stacks, a central window at most ``size`` pixels wide."""
    with open_raster(post) as a, open_raster(stack) as b:
        names_a = list(a.descriptions)
        names_b = list(b.descriptions)
        band = next((n for n in ("B08", "B8A", "B12", "B11", "B04") if n in names_a and n in names_b), None)
        if band is None:
            raise InputDataError(f"{stack.name}: no band in common with the post-fire scene to check the alignment")
        h, w = a.height, a.width
        r0, c0 = max(0, (h - size) // 2), max(0, (w - size) // 2)
        from rasterio.windows import Window

        win = Window(c0, r0, min(size, w), min(size, h))
        return (a.read(names_a.index(band) + 1, window=win).astype("float32"),
                b.read(names_b.index(band) + 1, window=win).astype("float32"))


def measure_alignment(pre_stack: Path, post_stack: Path) -> tuple[float, float, float]:
    """(rows, columns, peak strength) offset of a pre-fire stack against the post-fire stack
    (see :func:`estimate_shift`)."""
    ref, mov = _shift_band(pre_stack, post_stack)
    return estimate_shift(ref, mov)


@dataclass
class BlockPick:
    """What :func:`first_clear` chose for one block.

    Attributes
    ----------
    values
        (bands, rows, columns) float32 reflectance of the chosen source (NaN: none).
    masks
        uint8 mask codes of the chosen source (:data:`~geofire.sentinel2.stack.MASK_NODATA`: none).
    source
        int16 index of the source each pixel came from (-1: none).
    counts
        Pixels taken from each source.
    """

    values: np.ndarray
    masks: np.ndarray
    source: np.ndarray
    counts: np.ndarray


def first_clear(read: Callable[[int], tuple[np.ndarray, np.ndarray]], n: int, shape: tuple[int, int], n_bands: int,
                *, names: Sequence[str] = (), obscured: Callable[[dict[str, np.ndarray]], np.ndarray] | None = None,
                fallback: bool = False) -> BlockPick:
    """Per pixel of one block, the first source in priority order that sees the ground clearly.

    The per-pixel rule of the pre-fire composite (newest pass first) and of a mosaic of tiles
    (:mod:`geofire.sentinel2.mosaic`): a source is read only while some pixel still lacks a clear view.

    Parameters
    ----------
    read
        ``read(k)`` -> (values ``(n_bands, rows, cols)`` float32 reflectance, NaN no data;
        uint8 mask codes) of source ``k`` on the block; sources are tried ``0, 1, ...``.
    n
        Number of sources.
    shape
        (rows, columns) of the block.
    n_bands
        Bands per source.
    names
        Band names, for ``obscured``.
    obscured
        Given a source's bands (name -> reflectance), True where the ground is not seen although
        the masks say clear (cloud, smoke or snow found from the spectra).
    fallback
        Where no source is clear, keep the first source that has data at all (with its cloud,
        shadow or snow mask code) instead of leaving the pixel empty: what a post-fire mosaic
        needs, since a cloud over the fire is still what the pass saw.

    Returns
    -------
    BlockPick
        The values, mask codes and source index chosen per pixel, and the count per source.
    """
    values = np.full((n_bands, *shape), np.nan, dtype="float32")
    masks = np.full(shape, MASK_NODATA, dtype="uint8")
    source = np.full(shape, -1, dtype="int16")
    todo = np.ones(shape, dtype=bool)  # no clear view yet
    have = np.zeros(shape, dtype=bool)  # some data (only tracked for the fallback)
    for k in range(n):
        if not todo.any():
            break
        vals, m = read(k)
        data = np.isfinite(vals).all(axis=0) & (m != MASK_NODATA)
        clear = todo & data & np.isin(m, _CLEAR)
        if obscured is not None and clear.any():
            clear &= ~obscured(dict(zip(names, vals, strict=True)))
        take = clear | (~have & data & todo) if fallback else clear
        np.copyto(values, vals, where=take)  # a broadcast mask: far cheaper than boolean indexing
        np.copyto(masks, m, where=take)
        source[take] = k
        todo &= ~clear
        if fallback:
            have |= data
    counts = np.bincount(source[source >= 0].ravel(), minlength=n).astype("int64")
    return BlockPick(values, masks, source, counts)


@dataclass
class PreFireComposite:
    """What :func:`composite_pre_fire` made.

    Attributes
    ----------
    bands
        Bands of the composite (those every used candidate has).
    dates
        ISO date of each candidate used -> fraction of the grid it filled.
    unfilled
        Fraction of the grid no candidate saw clearly.
    """

    bands: list[str]
    dates: dict[str, float]
    unfilled: float


def composite_pre_fire(stacks: Sequence[tuple[Path, Path, datetime | None]], grid: GeoGrid, out_stack: Path,
                       out_masks: Path, out_date: Path, *, block: int = 1024, labels: Sequence[str] | None = None,
                       obscured: Callable[[dict[str, np.ndarray]], np.ndarray] | None = None,
                       progress: Callable[[str], None] | None = None) -> PreFireComposite:
    """Per pixel, the latest clear observation of the candidate stacks.

    Parameters
    ----------
    stacks
        (stack, masks, sensing time) of each candidate on ``grid``, newest first.
    grid
        The processing grid.
    out_stack, out_masks
        The composite's band stack and masks (the ``s2_stack`` / ``s2_masks`` layout).
    out_date
        A uint32 raster of the date each pixel came from as ``YYYYMMDD`` (0: none,
        :data:`DATE_UNKNOWN`: from a scene whose date is not known).
    block
        Block size (pixels).
    labels
        The candidates' names for the record (default: the stack file names).
    obscured
        Given one candidate block's bands (name -> reflectance), True where the ground is not
        seen although the masks say clear (a scene without SCL: cloud, smoke or snow found from
        the spectra). Those pixels are taken from an older pass.
    progress
        Called with one message per block.

    Returns
    -------
    PreFireComposite
        Bands, the share each date filled, the share nobody saw.
    """
    from geofire.sentinel2.ingest import MASK_CODES_TAG, BlockWriter

    common: list[str] | None = None
    for stack, _, _ in stacks:
        with open_raster(stack) as ds:
            names = [d for d in ds.descriptions if d]
        common = names if common is None else [n for n in common if n in names]
    if not common:
        raise InputDataError("satellite.pre_fire: the pre-fire scenes have no band in common")
    dates = [int(t.strftime("%Y%m%d")) if t else DATE_UNKNOWN for _, _, t in stacks]
    names = list(labels) if labels is not None else [Path(s).name for s, _, _ in stacks]
    filled = np.zeros(len(stacks), dtype="int64")
    newest = next((t for _, _, t in stacks if t is not None), None)
    tags = {"SENSING_TIME": newest.strftime("%Y-%m-%dT%H:%M:%SZ") if newest else "",
            "PRE_FIRE_COMPOSITE": json.dumps([{"scene": n, "date": str(d)} for n, d in zip(names, dates, strict=True)])}
    srcs = [(open_raster(s), open_raster(m)) for s, m, _ in stacks]
    try:
        idx = [[list(ds.descriptions).index(n) + 1 for n in common] for ds, _ in srcs]
        blocks = list(iter_blocks(grid, block))
        with BlockWriter(out_stack, grid, count=len(common), descriptions=common, tags=tags, cog=False) as sw, \
                BlockWriter(out_masks, grid, count=1, dtype="uint8", cog=False, tags={"CODES": MASK_CODES_TAG},
                            overview_resampling="nearest") as mw, \
                BlockWriter(out_date, grid, count=1, dtype="uint32", nodata=0, overview_resampling="nearest",
                            descriptions=["date of the pre-fire observation (YYYYMMDD; 0 none, 1 unknown)"],
                            tags=tags) as dw:
            codes = np.array([0, *dates], dtype="uint32")  # source -1 (none) -> 0
            for bi, (core, _, _) in enumerate(blocks):
                def read(k: int, core: Window = core) -> tuple[np.ndarray, np.ndarray]:
                    ds, mds = srcs[k]
                    return ds.read(idx[k], window=core).astype("float32"), mds.read(1, window=core)

                pick = first_clear(read, len(srcs), (int(core.height), int(core.width)), len(common),
                                   names=common, obscured=obscured)
                filled += pick.counts
                for b in range(len(common)):
                    sw.write(pick.values[b], core, band=b + 1)
                mw.write(pick.masks, core, band=1)
                dw.write(codes[pick.source + 1], core, band=1)
                if progress and len(blocks) > 1:
                    progress(f"pre-fire composite block {bi + 1}/{len(blocks)}")
    finally:
        for ds, mds in srcs:
            ds.close()
            mds.close()
    n = grid.width * grid.height
    used = {(datetime.strptime(str(d), "%Y%m%d").date().isoformat() if d != DATE_UNKNOWN else name):
            round(int(f) / n, 4) for name, d, f in zip(names, dates, filled, strict=True) if f}
    unfilled = round(1.0 - int(filled.sum()) / n, 4)
    log.info("pre-fire composite: %s; %.1f%% seen by none", used, 100 * unfilled)
    return PreFireComposite(common, used, unfilled if not math.isclose(unfilled, 0.0, abs_tol=1e-9) else 0.0)
