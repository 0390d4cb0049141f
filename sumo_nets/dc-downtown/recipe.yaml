# Downtown Washington DC from DC's own street centerlines (no OSM extract of DC is at hand):
# the box of the 2024 AADT count segments, about 4.4 x 2.3 km, Dupont, Logan and
# Thomas circles down to the Mall. `patrol nets build --scenario dc-downtown`
name: dc-downtown
kind: dc_gis
city: dc
timezone: America/New_York
date_window: {start: 2024-10-01, end: 2024-12-31}   # the forecaster's DC test months
source:
  blocks: dc/network/dc_street_blocks_citywide_crash2022.parquet
  major_roads: dc/network/dc_ddot_major_roads_2016.geojson
bbox: aadt              # = total bounds of dc/network/dc_ddot_aadt_2024_downtown_segments.geojson
min_scc_share: 0.9
traffic:
  mode: counts          # routeSampler matched to DDOT 2024 AADT x the hourly profile
  scale: 1.0            # share of the counted volume to simulate
  candidates: 600       # candidate routes (randomTrips, fringe factor 10) to sample from
stations:
  count: 2              # no fuel-station data: placed by the grid rule
start_edges: 8
patrol: {tank_l: 45.0}
# Per-class lanes (two-way, one-way) and speeds: see DEFAULT_TYPES in sumo_nets/dc_gis.py
types: {}
