"""sumo_nets."""
