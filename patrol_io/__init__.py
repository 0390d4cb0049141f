"""The contracts every part of the testbed shares, in one leaf package.

``patrol_sim`` (the simulator side) and ``forecasting`` (the risk side) never
import each other; both import this package, which imports nothing of the
project (docs/architecture.md):

- :mod:`patrol_io.scenario_file`: ``scenario.yaml`` — its schema version,
  reading and writing, and where a scenario keeps its risk tables;
- :mod:`patrol_io.risk_tables`: the ``zone_risk`` / ``edge_zone`` / ``edge_risk``
  tables — columns, dtypes, the window rule, the one writer, the one reader;
- :mod:`patrol_io.vehicle`: the patrol vehicle's SUMO names;
- :mod:`patrol_io.sumo_home`: SUMO's binaries and tools, found at run time;
- :mod:`patrol_io.data_dir`: where the real data is;
- :mod:`patrol_io.shifts`: the patrol shifts (DAY, EVENING, MIDNIGHT).
"""
