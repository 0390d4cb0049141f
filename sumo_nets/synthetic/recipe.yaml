# The embedded default: a synthetic city made by netgenerate-style plain XML
# and netconvert, georeferenced at a real place so lat/lon, H3 zones and maps work.
kind: synthetic
name: synthetic
city: synthetic
timezone: America/New_York
# Fictional city placed on farmland in Lancaster County, PA (UTM 18N).
center_lat: 40.0
center_lon: -76.0
grid:
  n: 16               # 16 x 16 = 256 junctions
  spacing_m: 125      # block length
  jitter_m: 6         # random node displacement, so angles are not all 90 degrees
  arterial_every: 5   # every 5th street: 2 lanes each way, 50 km/h, signals at crossings
  diagonal: true      # one diagonal avenue SW -> NE (6-exit junctions)
speeds_kmh: {arterial: 50, collector: 40, local: 30}
demand:
  # background vehicles inserted per hour at the daily peak; the hourly profile
  # (HOURLY_DEMAND in synthetic.py) scales it; covers 32 h (day + next morning).
  peak_veh_per_hour: 1800
  min_trip_m: 400
stations: 2
date_window: {start: 2024-10-01, end: 2024-10-28}
tank_l: 45
# Planted risk until the forecasting stage replaces it: Gaussian hotspots.
hotspots:
  - {dx_m: -450, dy_m: 350, sigma_m: 180, weight: 1.0, profile: evening}
  - {dx_m: 500, dy_m: 450, sigma_m: 220, weight: 0.7, profile: night}
  - {dx_m: 300, dy_m: -500, sigma_m: 160, weight: 0.8, profile: day}
  - {dx_m: -400, dy_m: -350, sigma_m: 250, weight: 0.5, profile: evening}
background_rate: 0.15   # share of risk spread uniformly
incidents_per_day: 40   # expected severity-weighted incidents per day, whole city
h3_resolution: 9
