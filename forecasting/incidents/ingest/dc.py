"""DC MPD "Crime Incidents in YYYY" files (and the synthetic log written in that schema).

The 25 portal columns (X, Y, CCN, REPORT_DAT, SHIFT, METHOD, OFFENSE, BLOCK,
XBLOCK, YBLOCK, WARD, ANC, DISTRICT, PSA, NEIGHBORHOOD_CLUSTER, BLOCK_GROUP,
CENSUS_TRACT, VOTING_PRECINCT, LATITUDE, LONGITUDE, BID, START_DATE, END_DATE,
OBJECTID, OCTO_RECORD_ID) and the variants met in re-exports: ``REPORT_DATE``,
ISO times, tab-separated files with reduced columns, numbers written as floats
(``8.0``), X/Y as lon/lat in some years and as Maryland state plane in others.
Times are UTC. ``METHOD`` is the weapon (GUN / KNIFE / OTHERS).
"""

from __future__ import annotations

from forecasting.incidents.ingest._columns import SourceSchema

TIMEZONE = "America/New_York"
STATE_PLANE = "EPSG:26985"  # NAD83 / Maryland (metres): XBLOCK/YBLOCK

SCHEMA = SourceSchema(
    name="DC MPD crime incidents",
    aliases={
        "id": ("CCN",),
        "reported": ("REPORT_DAT", "REPORT_DATE", "REPORTDATE"),
        "occurred": ("START_DATE", "START_DAT", "STARTDATE"),
        "ended": ("END_DATE", "END_DAT"),
        "offense": ("OFFENSE",),
        "method": ("METHOD",),
        "shift": ("SHIFT",),
        "lat": ("LATITUDE", "LAT"),
        "lon": ("LONGITUDE", "LON", "LNG"),
        "xblock": ("XBLOCK",),
        "yblock": ("YBLOCK",),
        "x": ("X",),
        "y": ("Y",),
        "object_id": ("OBJECTID", "OCTO_RECORD_ID"),
        "ward": ("WARD",),
        "psa": ("PSA",),
        "district": ("DISTRICT",),
        "neighborhood_cluster": ("NEIGHBORHOOD_CLUSTER",),
        "block_group": ("BLOCK_GROUP",),
        "anc": ("ANC",),
        "census_tract": ("CENSUS_TRACT",),
        "voting_precinct": ("VOTING_PRECINCT",),
        "bid": ("BID",),
        "block": ("BLOCK",),
    },
    required=("id", "reported", "offense"),
    one_of=(("lat+lon", "xblock+yblock", "x+y"),),
)

# The row's own administrative fields, kept as src_<name>.
SOURCE_ADMIN = (
    "ward",
    "psa",
    "district",
    "neighborhood_cluster",
    "block_group",
    "anc",
    "census_tract",
    "voting_precinct",
    "bid",
    "block",
    "shift",
)
# Of those, numbers that re-exports write as floats ("8.0" -> "8").
INTEGER_LIKE = ("ward", "psa", "district")
