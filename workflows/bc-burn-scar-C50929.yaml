# Real-data check of the burned-area mask: a cloud-free post-fire Sentinel-2 composite
# (B12, B11, B9, ENVI, BC Albers) of BC Wildfire Service fire C50929, scored against the official
# BCWS fire perimeter (bcgov/wps-research, Apache-2.0; contains modified Copernicus Sentinel data).
# Burned = the scene-adaptive single-image rule (a two-part mixture of the scene's own NBR2 /
# NBR histogram, accepted only below the published breaks; see docs/satellite.md), MMU 1 ha;
# nothing is tuned on this scene.
name: bc-burn-scar-C50929
description: Burned area of fire C50929 vs the BCWS perimeter (real data, IoU/F1 in fire_summary.json)
aoi: ../aoi/bc-C50929-burn-scar.geojson
crs: EPSG:3005
reference_time: 2026-08-10T00:00:00Z
resolution_m: 20

satellite:
  scene: ../tests/data/sentinel2/bc-C50929-burn-scar/C50929_mrap_prepost.bin
  dn_scale: 10000
  dn_offset: 0
  active_fire:
    algorithms: [liu2021, murphy2016]
    primary: vote
    nir_band: B09
  burned_area:
    method: auto
    min_mapping_unit_m2: 10000
  validation:
    reference: ../tests/data/sentinel2/bc-C50929-burn-scar/DERIVED_C50929_bcws_perimeter.tif
    product: burned_area
