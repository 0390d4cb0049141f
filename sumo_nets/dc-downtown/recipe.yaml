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
# Downtown DC is signalised at nearly every crossing; DDOT's signal inventory is not at
# hand, so guess a signal wherever the incoming lanes' speeds sum to >= 40 m/s (any
# 4-way crossing at 20 mph; netconvert's default 69.4 m/s only catches arterial pairs).
# The crossings left unsignalised get priority (the higher class goes first) rather than
# netconvert's right-before-left for slow streets, where all of a crossing's approaches
# yield and the peak locks up; the guessed signals are actuated (they extend a green
# while vehicles keep coming) instead of fixed 90-s programs. docs/networks.md has the
# figures, with and without.
netconvert_extra: ["--tls.guess.threshold", "40",
                   "--junctions.right-before-left.speed-threshold", "0",
                   "--tls.default-type", "actuated"]
# A block the major-road match missed takes its street's class when at least a third of
# the street's blocks matched it (Massachusetts, New York, Rhode Island Ave NW had
# one-lane "local" blocks between arterial ones).
street_class_share: 0.33
traffic:
  mode: counts          # route flows fitted to DDOT 2024 AADT x the hourly profile
  # Share of the counted volume simulated: the highest that holds the morning and the
  # evening peaks. At 0.75 and 1.0 (~775 k vehicles/day) this network, with no lane or
  # signal data from DDOT, gridlocks within the peak hour (docs/networks.md, "Why
  # dc-downtown jams"). The fit is reported against the scaled targets (count_fit.json).
  scale: 0.5
  # Background vehicles reroute on current travel times every 120 s (SUMO's rerouting
  # device), as drivers avoid a queue; without it even 0.25 locks up by the second hour.
  rerouting_period_s: 120
  # SUMO's routing options (docs/networks.md, "Profile"): A* finds paths as fast as
  # Dijkstra's (ties may go another way) exploring a third fewer edges; rerouting is a
  # third of SUMO's time here, and A* saved 7 % of the peak's CPU, the traffic unchanged.
  # Measured and not kept: CH, CHWrapper and CCH (slower: each rebuilds or re-customizes
  # on every weight update), adaptation every 10 s and --no-internal-links (the traffic
  # moves beyond another seed's spread), the actuated detectors' settings (no faster).
  routing: {routing-algorithm: astar}
  candidates: 4000      # candidate routes (randomTrips, fringe factor 10) the fit draws on
stations:
  count: 2              # no fuel-station data: placed by the grid rule
start_edges: 8
patrol: {tank_l: 45.0}
# Per-class lanes (two-way, one-way) and speeds: see DEFAULT_TYPES in sumo_nets/dc_gis.py
types: {}
