"""The one incident schema both cities are ingested into (``incidents.parquet``).

Every reader (DC MPD, Seattle SPD, the synthetic log) produces exactly these
columns, in this order; city-specific administrative units follow them.
`time` is *the* time of an incident: when it occurred (``occurred``) where that
is present and plausible, else when it was reported (``reported``);
``time_source`` says which, and ``report_lag_h`` keeps the lag.
"""

from __future__ import annotations

import pyarrow as pa

SCHEMA_VERSION = 1

TS = pa.timestamp("us", tz="UTC")  # stored in UTC; ``timezone`` column gives the local zone

CORE_FIELDS: list[pa.Field] = [
    pa.field("incident_id", pa.string(), nullable=False),  # "<city>:<source id>"
    pa.field("city", pa.string(), nullable=False),  # dc | seattle | synthetic
    pa.field("source_id", pa.string()),  # the row's own id (CCN, Offense ID)
    pa.field("source_file", pa.string()),
    pa.field("source_row", pa.int64()),  # 1-based data row in source_file
    pa.field("time", TS, nullable=False),
    pa.field("time_source", pa.string()),  # "occurred" | "reported"
    pa.field("occurred", TS),
    pa.field("reported", TS),
    pa.field("report_lag_h", pa.float64()),
    pa.field("timezone", pa.string()),  # IANA zone for local hours, e.g. America/New_York
    pa.field("offense", pa.string()),  # raw label as in the file
    pa.field("offense_code", pa.string()),  # NIBRS code (Seattle) / normalised label (DC)
    pa.field(
        "offense_group", pa.string()
    ),  # homicide, sex_offense, robbery, assault, burglary, theft, motor_vehicle_theft, arson, ...
    pa.field("severity", pa.float64(), nullable=False),  # forecasting/incidents/severity.py index
    pa.field("is_violent", pa.bool_()),
    pa.field("is_property", pa.bool_()),
    pa.field("weapon_involved", pa.bool_()),
    pa.field("weapon", pa.string()),  # DC METHOD: GUN / KNIFE / OTHERS
    pa.field("shift", pa.string()),  # DAY | EVENING | MIDNIGHT (from local time)
    pa.field("lat", pa.float64(), nullable=False),
    pa.field("lon", pa.float64(), nullable=False),
]

CORE_COLUMNS = [f.name for f in CORE_FIELDS]

# Quarantine files hold the raw row (as strings) plus these.
QUARANTINE_COLUMNS = ["source_file", "source_row", "reason", "detail"]
