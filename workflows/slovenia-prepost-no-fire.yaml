# Real-data negative control of the change detection: real Sentinel-2 L1C passes over one place in
# Slovenia with no fire (eo-learn example data, MIT; contains modified Copernicus Sentinel data).
# Post-fire view: scene 3; pre-fire views: scenes 4 and 2 (clear), composited per pixel. The files
# carry no dates: their pixels are marked 1 ("date unknown") in rasters/pre_fire_date.tif.
# Expected: every pre-fire pass lines up (< 1 px) and no pixel is called burned.
name: slovenia-prepost-no-fire
description: Change detection on real unburned passes (Slovenia L1C) - 0 burned pixels expected
aoi: ../aoi/slovenia-no-fire.geojson
crs: EPSG:32633
reference_time: 2015-08-30T10:05:47Z
resolution_m: 10
margin_m: 0

satellite:
  scene: ../tests/data/sentinel2/slovenia-L1C-no-fire/DERIVED_slovenia_L1C_scene3.tif
  sensing_time: 2015-08-30T10:05:47Z
  pre_fire:
    - ../tests/data/sentinel2/slovenia-L1C-no-fire/DERIVED_slovenia_L1C_scene4.tif
    - ../tests/data/sentinel2/slovenia-L1C-no-fire/DERIVED_slovenia_L1C_scene2.tif
  active_fire:
    biome: temperate_broadleaf_forest
