# The bundled demo: every stage, end to end, on a SYNTHETIC scenario placed at the paper's case
# study (Jinyun Mountain, Beibei District, Chongqing, 2022-08-24, UTM 48N).
# Inputs come from `geofire synth demo --out data/demo` (deterministic; `make demo` runs it).
# Paths are relative to this file.
name: demo
description: Synthetic Jinyun Mountain wildfire (after Liu & Sziranyi) - every stage end to end
synthetic: true
aoi: ../aoi/demo.geojson
crs: null                              # the AOI's UTM zone: EPSG:32648 (UTM 48N)
reference_time: 2022-08-24T03:35:41Z   # the Sentinel-2 pass: fire arrival minutes count from here
resolution_m: 10

# 1. Satellite: Sentinel-2 L2A .SAFE -> reflectance stack -> fire products (docs/satellite.md)
satellite:
  scene: ../data/demo/S2A_MSIL2A_20220824T033541_N0510_R060_T48RXU_20220824T070802.SAFE
  active_fire:
    algorithms: [sentinel_hub, hu2021, liu2021, murphy2016]
    primary: vote                      # a pixel is fire when >= min_votes detectors agree
    min_votes: 2
    biome: temperate_conifer_forest    # Hu et al. (2021) have no subtropical broadleaf class; on this scene the
                                       # temperate coefficients flag 418 px (truth 488), tropical_moist 4931
  burned_area:
    method: nbr2                       # no pre-fire scene: NBR2 with its literature threshold
  smoke:
    enabled: true                      # smoke mask + plume direction -> wind estimate

# 2. Drone: UAV ortho -> D-LinkNet road mask -> graph; merged with the road vectors (docs/roads.md)
roads:
  ortho: ../data/demo/uav/uav_ortho.tif
  bands: [red, green, blue, nir]
  model: bundled-uav                   # CPU-lite D-LinkNet for R, G, B, NIR UAV orthos, trained on generator
                                       # windows outside this footprint (docs/roads.md, "Bundled UAV model")
  ndvi_source: uav                     # road condition from the UAV's NIR/red
  tta: true                            # 8-fold flips/rotations (18 s here): better on the tuning windows
  graph:                               # chosen for this model on tuning windows, never on this ortho
    gap_angle_deg: 45                  #   (benchmarks/tune_road_graph.py --tta)
    join_m: 45
  vectors:
    path: ../data/demo/roads.geojson   # vector roads win where both exist
  dem: ../data/demo/dem.tif            # walking speeds from slope (Tobler)

# 3. Fire spread from the detected fire (docs/fire-spread.md)
fire_spread:
  model: rothermel
  horizon_h: 6
  isochrone_interval_min: 30
  dem: ../data/demo/dem.tif            # slope
  ignition:
    use_satellite: true                # active fire + burned area at the pass time
  fuel:
    from_ndvi: true                    # NDVI classes of the satellite step -> fuel models
  moisture:
    scenario: D1L1                     # August 2022 Chongqing heatwave: very dry
  wind:
    from_smoke: true                   # direction from the smoke plume (fallback: from_deg)
    from_deg: 225
    speed_mps: 4.5
    height: 10m
  ensemble:
    members: 16
    seed: 20220824

# 4. Escape routes against the fire arrival times (docs/routing.md)
routing:
  mode: walk
  safety_margin_s: 300                 # leave an edge at least 5 minutes before fire reaches it
  arrival_raster: fire_arrival_p10     # the pessimistic (early) ensemble quantile
  starts_file: ../data/demo/evacuees.geojson
  shelters_file: ../data/demo/shelters.geojson
  id_field: name
  alternatives: 3

# 5. GIS outputs (docs/outputs.md): styled GeoPackage, GeoJSON, COGs, quicklooks, STAC, QGIS project
outputs:
  place: Jinyun Mountain, Beibei, Chongqing (synthetic)   # the map sheet's title
  gpkg: true
  geojson: true
  qgis_project: true
  quicklooks: true
  stac: true
