"""The risk stage's tunable defaults, in a module that imports nothing (docs/risk.md).

The command line shows them in its help without loading the geospatial
stack; :mod:`forecasting.space.zones` and :mod:`forecasting.space.snap` use them.
"""

from __future__ import annotations

DEFAULT_H3_RES = 9  # ≈ 0.105 km² cells, edge ≈ 200 m: a few blocks each
# An incident farther than this from every drivable edge is counted as
# ``too_far`` and not snapped: MPD/SPD locations are block centroids on the
# street centreline, so a real block point lies within a few metres of a road;
# 60 m allows for wide avenues, medians and divided carriageways.
DEFAULT_MAX_SNAP_M = 60.0
# Gaussian KDE bandwidth along the roads (metres). Small: locations are block
# centroids and crime repeats at exactly those points (docs/risk.md).
DEFAULT_BANDWIDTH_M = 25.0
