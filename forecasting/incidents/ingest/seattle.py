"""Seattle SPD Crime Data (data.seattle.gov, dataset tazs-3rd5) in its published column sets.

The NIBRS file (2008-present): Report Number, Offense ID, Offense Start
DateTime, Offense End DateTime, Report DateTime, Group A B, Crime Against
Category, Offense Parent Group, Offense, Offense Code, Precinct, Sector, Beat,
MCPP, 100 Block Address, Longitude, Latitude — as the portal's CSV (US dates,
``01/01/2018 12:36:00 AM``), as the Socrata API's field names
(``offense_start_datetime``, ISO dates) and the later renamed export
(``Offense Date``, ``NIBRS_offense_code``, ``Neighborhood``, ``Block Address``).
Times are naive local time. The pre-NIBRS "Police Report Incident" export has
no NIBRS codes and is refused with a message, as is any file missing the
required columns.
"""

from __future__ import annotations

from forecasting.incidents.ingest._columns import SourceSchema

TIMEZONE = "America/Los_Angeles"
OUTSIDE_BEAT = "99"  # SPD's beat for water / outside the city

SCHEMA = SourceSchema(
    name="Seattle SPD Crime Data",
    aliases={
        "id": ("Offense ID", "offense_id"),
        "report_number": ("Report Number", "report_number"),
        "occurred": ("Offense Start DateTime", "offense_start_datetime", "Offense Date"),
        "ended": ("Offense End DateTime", "offense_end_datetime"),
        "reported": ("Report DateTime", "report_datetime", "Report Date Time"),
        "offense_code": (
            "Offense Code",
            "offense_code",
            "NIBRS_offense_code",
            "NIBRS Offense Code",
        ),
        "offense": ("Offense", "offense", "NIBRS Offense Code Description"),
        "offense_parent_group": (
            "Offense Parent Group",
            "offense_parent_group",
            "Offense Category",
        ),
        "crime_against": (
            "Crime Against Category",
            "crime_against_category",
            "NIBRS Crime Against Category",
        ),
        "group_a_b": ("Group A B", "group_a_b", "NIBRS Group AB"),
        "precinct": ("Precinct",),
        "sector": ("Sector",),
        "beat": ("Beat",),
        "mcpp": ("MCPP", "Neighborhood"),
        "address": ("100 Block Address", "_100_block_address", "Block Address"),
        "lon": ("Longitude", "longitude"),
        "lat": ("Latitude", "latitude"),
    },
    required=("id", "offense_code", "reported"),
    one_of=(("lat+lon",),),
    refuse={
        "Summarized Offense Description": (
            "this is the pre-2019 'Seattle Police Department Police Report Incident' export, "
            "which has no NIBRS offense codes; use the SPD Crime Data file (tazs-3rd5)"
        ),
        "Crime Subcategory": (
            "this is the 'Crime Data' export (2008-2019, SPD crime subcategories, no NIBRS "
            "offense codes); use the SPD Crime Data file (tazs-3rd5)"
        ),
    },
)

SOURCE_ADMIN = (
    "beat",
    "mcpp",
    "precinct",
    "sector",
    "report_number",
    "offense_parent_group",
    "crime_against",
    "group_a_b",
    "address",
)
