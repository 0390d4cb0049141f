"""A built city's clock and calendar: its time zone and date window (docs/networks.md).

Episodes are shifts in local time (DAY 07-15, …) on calendar dates, and the
risk tables are hourly in local time, so an ad-hoc build must know both. They
come, in this order, from ``--tz`` / ``--dates``, a ``--city`` preset (the
shipped recipe of that city: its time zone and the date window its crime data
covers), and, for the time zone only, the extract's location looked up with
``timezonefinder``. Nothing falls back to UTC without being told.
"""

from __future__ import annotations

import datetime as dt
import zoneinfo
from dataclasses import dataclass
from typing import Any

from sumo_nets.assemble import DEFAULT_DATE_WINDOW
from sumo_nets.recipes import CITY_PRESETS, load_recipe


class CitySettingsError(ValueError):
    """A time zone or date window that cannot be used; the message names the flag to pass."""


@dataclass(frozen=True)
class CitySettings:
    """What goes into scenario.yaml (city, timezone, date_window) and where each came from."""

    city: str
    timezone: str
    date_window: tuple[dt.date, dt.date]
    timezone_from: str  # "--tz", "--city seattle", "location (timezonefinder)"
    dates_from: str  # "--dates", "--city seattle", "default"

    def recipe_keys(self) -> dict[str, Any]:
        """The recipe keys the assembler reads."""
        start, end = self.date_window
        return {
            "city": self.city,
            "timezone": self.timezone,
            "date_window": {"start": start.isoformat(), "end": end.isoformat()},
        }

    def describe(self) -> str:
        start, end = self.date_window
        return (
            f"time zone {self.timezone} (from {self.timezone_from}), dates {start}..{end} "
            f"(from {self.dates_from})"
        )


def parse_dates(text: str) -> tuple[dt.date, dt.date]:
    """``START:END`` (inclusive ISO dates) as a date window."""
    start, sep, end = text.partition(":")
    try:
        window = (dt.date.fromisoformat(start), dt.date.fromisoformat(end))
    except ValueError:
        window = None
    if not sep or window is None or window[0] > window[1]:
        msg = f"--dates {text!r}: give START:END as ISO dates, START <= END (2024-01-01:2024-12-31)"
        raise CitySettingsError(msg)
    return window


def check_timezone(name: str) -> str:
    """An IANA time zone name, or a refusal naming ``--tz``."""
    try:
        zoneinfo.ZoneInfo(name)
    except (zoneinfo.ZoneInfoNotFoundError, ValueError) as exc:
        msg = f"--tz {name!r} is not an IANA time zone (e.g. America/Chicago, Europe/Berlin)"
        raise CitySettingsError(msg) from exc
    return name


def timezone_at(lon: float, lat: float) -> str:
    """The civil time zone at a point (timezonefinder's offline polygons), or a refusal."""
    from timezonefinder import TimezoneFinder

    name = TimezoneFinder().timezone_at(lng=lon, lat=lat)
    if name is None or name.startswith("Etc/"):  # open sea: a nautical zone, no civil time
        msg = (
            f"no civil time zone at lon {lon:.4f}, lat {lat:.4f} (found {name!r}): "
            "pass --tz ZONE (an IANA name) or --city dc|seattle"
        )
        raise CitySettingsError(msg)
    return name


def city_settings(
    *,
    name: str,
    centre: tuple[float, float] | None,
    city: str | None = None,
    tz: str | None = None,
    dates: str | None = None,
) -> CitySettings:
    """The time zone and date window of a build, from the flags, the preset or the location.

    ``centre`` is the extract's (lon, lat) centre, used only when neither ``tz`` nor
    ``city`` gives the time zone.
    """
    preset: dict[str, Any] = {}
    if city is not None:
        if city not in CITY_PRESETS:
            msg = f"--city {city!r}: known presets are {sorted(CITY_PRESETS)}; or pass --tz"
            raise CitySettingsError(msg)
        preset = load_recipe(CITY_PRESETS[city])
    if tz is not None:
        timezone, tz_from = check_timezone(tz), "--tz"
    elif preset:
        timezone, tz_from = str(preset["timezone"]), f"--city {city}"
    elif centre is not None:
        timezone, tz_from = timezone_at(*centre), "location (timezonefinder)"
    else:
        msg = f"{name}: the extract has no located nodes to find a time zone at: pass --tz ZONE"
        raise CitySettingsError(msg)
    if dates is not None:
        window, dates_from = parse_dates(dates), "--dates"
    elif preset:
        w = preset["date_window"]
        window = (dt.date.fromisoformat(str(w["start"])), dt.date.fromisoformat(str(w["end"])))
        dates_from = f"--city {city}"
    else:
        window, dates_from = DEFAULT_DATE_WINDOW, "default; --dates START:END to change"
    return CitySettings(str(city or name), timezone, window, tz_from, dates_from)
