"""GIS outputs of a run: styled GeoPackage, RFC 7946 GeoJSON, COG checks, quicklooks, STAC and
a QGIS project.

Modules (import what you need; nothing heavy is imported here):

* :mod:`geofire.export.geojson` -- ``write_geojson`` (RFC 7946 writer), ``validate_geojson``;
* :mod:`geofire.export.cog` -- ``validate_cog``, ``ensure_cog``;
* :mod:`geofire.export.styles` -- QML styles (vector and raster) after the paper's colours;
* :mod:`geofire.export.gpkg` -- the run's GeoPackage with styles in ``layer_styles``;
* :mod:`geofire.export.qgis_project` -- the ``.qgz`` project;
* :mod:`geofire.export.qgis_sld` -- SLD versions of the styles, exported by QGIS (PyQGIS child);
* :mod:`geofire.export.figures` -- map axes, scale bar, north arrow, legend, input label;
* :mod:`geofire.export.quicklooks` -- the paper's figures and the fire/route GIF;
* :mod:`geofire.export.stac` -- the STAC static catalog;
* :mod:`geofire.export.run` -- ``export_run``: everything above for one run folder.

A fixture run folder to export in tests: :func:`geofire.testing.make_fixture_run`.
"""
