# Downtown Seattle from OpenStreetMap (Dec 2020 extract): Belltown, downtown core,
# Pioneer Square, International District, First Hill. `patrol nets build --scenario seattle-downtown`
name: seattle-downtown
kind: osm
city: seattle
timezone: America/Los_Angeles
date_window: {start: 2021-01-01, end: 2021-12-31}   # the forecaster's Seattle test year
source:
  osm: seattle/network/osm/seattle_osm_downtown_telenav_2020_clean.osm.gz
# W,S,E,N: the extract's core (98 % of its nodes); long ways running out of it are cut.
bbox: [-122.3500, 47.5870, -122.3160, 47.6180]
min_scc_share: 0.9
# No motorways: a downtown patrol does not patrol I-5 / SR 99, and in this box their
# pieces are cut at both ends (they leave the box), so they were dead ends: 32 of the
# 35 km that keeping the largest strongly connected part removed before.
netconvert_extra: ["--remove-edges.by-type", "highway.motorway,highway.motorway_link"]
traffic:
  mode: random          # no public counts here: randomTrips at a documented density
  peak_density: 6.0     # vehicles inserted per hour per lane-km in the peak hour (17:00)
stations:
  count: 2              # the extract has no amenity=fuel: placed by the grid rule
start_edges: 8
patrol: {tank_l: 45.0}
