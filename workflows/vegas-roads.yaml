# Real-data check of the road stage: the SpaceNet 3 Las Vegas tile AOI_2_Vegas_img0
# (WorldView-3 RGB pan-sharpened, ~0.3 m, EPSG:4326; SpaceNet data CC BY-SA 4.0, via CosmiQ/apls)
# -> road probability and mask (bundled CPU-lite D-LinkNet) -> skeleton -> road graph.
# Its ground-truth centrelines (tests/data/roads/vegas/AOI_2_Vegas_img0.geojson) are NOT an input:
# docs/roads.md reports IoU and APLS of this run against them (the right 30 % of the tile was
# held out of training; see docs/roads.md for the held-out numbers).
name: vegas-roads
description: SpaceNet Vegas tile -> road mask -> road graph (real data; scores in docs/roads.md)
aoi: ../aoi/vegas.geojson
reference_time: 2017-01-01T00:00:00Z
resolution_m: 1

roads:
  ortho: ../tests/data/roads/vegas/RGB-PanSharpen_AOI_2_Vegas_img0.tif
  bands: [red, green, blue, alpha]   # band 4 of the SpaceNet tile is an alpha band (all 255)
  model: bundled
  tile: 512
  overlap: 64
  tta: false
  threshold: 0.5
  ndvi_source: none                  # RGB only: no NIR, no Sentinel-2 here -> condition "unknown"
  graph:
    spur_m: 6
    gap_m: 15
    merge_m: 3
    min_component_m: 20
    simplify_m: 1
