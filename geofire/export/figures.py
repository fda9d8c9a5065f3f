"""Map-figure helpers for quicklooks: the export step's name for :mod:`geofire.cartography`.

A geofire map figure has a title with the place and the valid time, ticks in km, a scale bar,
a north arrow, a legend (a colour bar for the fire ramp) and a stamp saying whether its inputs
were synthetic or real (docs/architecture.md: synthetic inputs are labelled as such on every
output). The helpers live in :mod:`geofire.cartography`, below every stage, so that the stages'
own images (``routes.png``, ``road_graph.png``, ``fire_spread_*.png``, ``evacuation.png``) are
drawn with the same ones; this module re-exports them. Typical use::

    from geofire.export import figures as F

    fig, ax = F.map_axes(extent=grid.bounds, crs=grid.crs,
                         title=F.map_title("Jinyun", "road condition", observed_at))
    F.draw_roads(ax, F.road_segments(edges.geometry, edges["condition"]))
    F.add_scale_bar(ax)
    F.add_north_arrow(ax, crs=grid.crs)
    F.add_legend(ax, F.road_handles(("good", "poor")), outside=True)
    F.label_inputs(fig, synthetic=True)
    F.save_figure(fig, run_dir / "quicklooks/roads.png")

Axes are in the map CRS (projected, metres); the scale bar assumes metres. The north arrow
points to true north: it is turned from grid north by the meridian convergence at the map
centre (pyproj ``Proj.get_factors``; about 0.7 degrees at the paper's site in UTM 48N).
"""

from __future__ import annotations

from geofire.cartography import (
    COLOURS,
    FIRE_RAMP,
    QUEUE_CLASSES,
    ROAD_CLASSES,
    STAMP_GID,
    FrameMaker,
    add_colorbar,
    add_fire_colorbar,
    add_legend,
    add_lines,
    add_north_arrow,
    add_scale_bar,
    draw_evacuees,
    draw_fire,
    draw_roads,
    draw_shelters,
    evacuee_classes,
    fire_cmap,
    fire_norm,
    imshow_extent,
    label_inputs,
    legible,
    line_handle,
    map_axes,
    map_title,
    marker_handle,
    nice_length,
    patch_handle,
    place_label,
    road_handles,
    road_segments,
    save_figure,
    true_north_angle,
    utc,
)

__all__ = [
    "COLOURS",
    "FIRE_RAMP",
    "QUEUE_CLASSES",
    "ROAD_CLASSES",
    "STAMP_GID",
    "map_axes",
    "map_title",
    "utc",
    "imshow_extent",
    "add_lines",
    "road_segments",
    "draw_roads",
    "road_handles",
    "fire_cmap",
    "fire_norm",
    "draw_fire",
    "add_colorbar",
    "add_fire_colorbar",
    "evacuee_classes",
    "draw_evacuees",
    "draw_shelters",
    "add_scale_bar",
    "add_north_arrow",
    "add_legend",
    "label_inputs",
    "place_label",
    "legible",
    "patch_handle",
    "line_handle",
    "marker_handle",
    "nice_length",
    "true_north_angle",
    "save_figure",
    "FrameMaker",
]
