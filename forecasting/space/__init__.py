"""Incidents in space: zones, the road network's geometry, snapping, hour-of-week risk tables, zone × hour tensors."""
