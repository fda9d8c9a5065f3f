# Change detection on the bundled SYNTHETIC demo: the fire pass differenced against two pre-fire
# passes (10 days before, with a cloud elsewhere; 20 days before, clear). Per pixel the latest
# clear pre-fire view is used (rasters/pre_fire_date.tif says which); burned area = dNBR >= 0.10
# confirmed by the post-fire scene; USGS severity classes in rasters/burn_severity.tif and the
# burn_severity layer. Inputs from `geofire synth demo --out data/demo`. Paths relative to this file.
name: demo-burn-severity
description: Synthetic Jinyun Mountain fire - pre/post change detection and burn severity
synthetic: true
aoi: ../aoi/demo.geojson
reference_time: 2022-08-24T03:35:41Z
resolution_m: 20

satellite:
  scene: ../data/demo/S2A_MSIL2A_20220824T033541_N0510_R060_T48RXU_20220824T070802.SAFE
  pre_fire:                            # newest first is not required: geofire sorts by sensing time
    - ../data/demo/pre_fire/S2A_MSIL2A_20220814T033541_N0510_R060_T48RXU_20220814T070802.SAFE
    - ../data/demo/pre_fire/S2A_MSIL2A_20220804T033541_N0510_R060_T48RXU_20220804T070802.SAFE
  burned_area:
    method: auto                       # dnbr: a pre-fire view is there
  validation:
    reference: ../data/demo/truth/burned.tif
    product: burned_area
