# Real-data check of the active-fire detectors: a Sentinel-2 L1C subset over an active
# flaming front in north-east British Columbia, 2023-05-14, with only bands B9, B11, B12
# (bcgov/wps-research, Apache-2.0; contains modified Copernicus Sentinel data 2023).
# Sentinel Hub (needs B02/B03) and Hu et al. (needs B04) are skipped with a message; TAI (Liu et
# al. 2021) and HOTMAP (Murphy et al. 2016) run with B09 as the stated NIR substitute for B8A.
name: bc-active-fire-2023
description: Active fire on the 2023-05-14 Sentinel-2 B9/B11/B12 subset, north-east BC (real data)
aoi: ../aoi/bc-2023-05-14-active-fire.geojson
crs: EPSG:32610
reference_time: 2023-05-14T00:00:00Z
resolution_m: 20

satellite:
  scene: ../tests/data/sentinel2/bc-2023-05-14-active-fire/G90292_20230514.tif
  dn_scale: 10000        # "L1C-style digital numbers (reflectance x 10000)", no offset (SOURCES.md)
  dn_offset: 0
  active_fire:
    algorithms: [sentinel_hub, hu2021, liu2021, murphy2016]
    primary: vote
    min_votes: 2         # both detectors that can run must agree
    biome: boreal_forest
    nir_band: B09        # the file has no B8A/B08
  burned_area:
    method: nbr2
  smoke:
    enabled: true        # skipped: needs B02/B04 (message in the log and fire_summary.json)
