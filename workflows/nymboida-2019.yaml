# Real-data escape routes: Nymboida / Mann River, New South Wales, September 2019.
# Roads: the Copernicus EMS rapid-mapping road network of EMSR408 AOI05 (transportationL,
#   (c) European Union, Copernicus Emergency Management Service).
# Fire: the real NASA FIRMS MODIS C6 hotspots of 9-12 Sep 2019 in AOI05 drive the fire-spread
#   step (calibrated on the hotspots up to the reference time, then a 48 h forecast with a
#   20-member ensemble; section from docs/fire-spread.md).
# Routing: evacuees in the settlements and rural localities west of the Nymboida River drive to
#   the shelters named below (the settlements east of the fire); every route stays ahead of the
#   predicted fire by at least the safety margin, and its slack is reported. Where no route is
#   safe any more the result says what blocks each shelter and where to shelter in place;
#   trigger_points gives every road node's latest safe departure.
# Paths are relative to this file.
name: nymboida-2019
description: Escape routes ahead of the FIRMS-driven fire forecast on the real EMSR408 AOI05 road network
aoi: ../aoi/nymboida-2019.geojson
reference_time: 2019-09-12T00:00:00Z
resolution_m: 200

roads:
  vectors:
    path: ../tests/data/cems/EMSR408_AOI05_DEL_PRODUCT_transportationL.json.gz
  ndvi_source: none           # no imagery here: road condition unknown, class speeds apply

fire_spread:
  model: rothermel
  horizon_h: 48
  isochrone_interval_min: 360
  ignition:
    use_satellite: false            # no Sentinel-2 scene in this workflow
    firms:
      path: ../tests/data/firms/DERIVED_firms_modis_in_EMSR408_AOI05.csv
      start: 2019-09-09T00:00:00Z   # the fire episode of 9-12 Sep 2019
      footprint_m: 500
  fuel: {model: TU5}                # eucalypt forest with shrub understorey
  moisture: {scenario: D1L1}        # drought spring 2019
  wind: {from_deg: 270, speed_mps: 5, height: 10m}
  calibration:
    from_firms: true
    ignition_window_h: 24
    restart: true
    bounds: [0.01, 10]
  ensemble:
    members: 20
    seed: 2019
    wind_direction_sd_deg: 30
    probability_hours: [6, 24, 48]

routing:
  mode: drive
  departure: 2019-09-12T00:00:00Z
  safety_margin_s: 1800             # leave every road 30 min before the fire gets there
  arrival_raster: fire_arrival_p10  # the early (cautious) end of the ensemble
  alternatives: 3
  starts:
    - {id: dalmorton, name: Dalmorton (Old Glen Innes Road), lon: 152.470, lat: -29.890}
    - {id: tyringham, name: Tyringham, lon: 152.550, lat: -30.220}
    - {id: hernani, name: Hernani (Waterfall Way), lon: 152.425, lat: -30.333}
    - {id: lowanna, name: Lowanna, lon: 152.900, lat: -30.210}
    # what-if: the same two places, leaving 24 h before the reference time (the arrival raster
    # holds the observed fire before it as negative minutes): routes exist, with finite slack
    - {id: tyringham-11sep, name: "Tyringham, leaving 11 Sep 00:00 UTC", lon: 152.550, lat: -30.220,
       depart: 2019-09-11T00:00:00Z}
    - {id: hernani-11sep, name: "Hernani, leaving 11 Sep 00:00 UTC", lon: 152.425, lat: -30.333,
       depart: 2019-09-11T00:00:00Z}
  shelters:
    - {id: nymboida, name: Nymboida (Armidale Road), lon: 152.735, lat: -29.930}
    - {id: coutts-crossing, name: Coutts Crossing, lon: 152.890, lat: -29.830}

outputs:
  place: Nymboida, New South Wales (EMSR408 AOI05)   # the map sheet's title
