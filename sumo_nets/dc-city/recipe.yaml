# All of Washington DC from DC's street centerlines, for scale (27 k edges).
# `patrol nets build --scenario dc-city`
name: dc-city
kind: dc_gis
city: dc
timezone: America/New_York
date_window: {start: 2024-10-01, end: 2024-12-31}
source:
  blocks: dc/network/dc_street_blocks_citywide_crash2022.parquet
  major_roads: dc/network/dc_ddot_major_roads_2016.geojson
bbox: null              # citywide
min_scc_share: 0.9
traffic:
  mode: random          # counts exist only downtown: randomTrips at a documented density
  peak_density: 1.0     # vehicles inserted per hour per lane-km in the peak hour
  max_trip_m: 5000      # straight-line trip length cap: urban trips are a few km
  # Trips, routed by SUMO as each vehicle departs: routing all 32 h up front (57 k trips
  # on 27 k edges) took 8.5 min here; an 8 h shift routes only its own third.
  routed: false
stations:
  count: 6              # placed by the grid rule
start_edges: 16
patrol: {tank_l: 45.0}
types: {}
