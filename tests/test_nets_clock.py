"""`patrol nets build-osm`: the time zone and date window of an ad-hoc build, never a silent UTC."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from testkit import grid_osm

from sumo_nets.city_settings import CitySettingsError, city_settings, parse_dates

PATROL = [sys.executable, "-m", "experiments.cli"]


def _build(osm: Path, build: Path, *flags: str) -> subprocess.CompletedProcess:
    return subprocess.run([*PATROL, "nets", "build-osm", "--osm", str(osm), "--name", "tiny",
                           "--build-dir", str(build), *flags],
                          capture_output=True, text=True, timeout=300)  # fmt: skip


def test_time_zone_comes_from_the_location_the_flag_or_the_city_preset(tmp_path: Path) -> None:
    osm = grid_osm(tmp_path / "tiny.osm", lon0=-122.330, lat0=47.690)  # north Seattle
    res = _build(osm, tmp_path / "a")
    assert res.returncode == 0, res.stderr[-2000:]
    doc = yaml.safe_load((tmp_path / "a/scenarios/tiny/scenario.yaml").read_text())
    assert doc["timezone"] == "America/Los_Angeles"  # not UTC: found at the extract
    assert doc["date_window"] == {"start": "2024-01-01", "end": "2024-12-31"}
    assert "time zone America/Los_Angeles, dates 2024-01-01..2024-12-31" in res.stdout
    readme = (tmp_path / "a/scenarios/tiny/README.md").read_text()
    assert "from location (timezonefinder)" in readme and "from default" in readme

    res = _build(osm, tmp_path / "b", "--city", "dc", "--dates", "2024-03-01:2024-03-31")
    assert res.returncode == 0, res.stderr[-2000:]
    doc = yaml.safe_load((tmp_path / "b/scenarios/tiny/scenario.yaml").read_text())
    assert (doc["city"], doc["timezone"]) == ("dc", "America/New_York")
    assert doc["date_window"] == {"start": "2024-03-01", "end": "2024-03-31"}
    readme = (tmp_path / "b/scenarios/tiny/README.md").read_text()
    assert "--city=dc --dates=2024-03-01:2024-03-31" in readme  # how it was built

    res = _build(osm, tmp_path / "c", "--tz", "Mars/Olympus")
    assert res.returncode == 2 and "--tz 'Mars/Olympus' is not an IANA time zone" in res.stderr
    assert not (tmp_path / "c/scenarios/tiny/tiny.net.xml").exists()  # refused before netconvert


def test_city_presets_dates_and_the_open_sea() -> None:
    sea = city_settings(name="x", centre=(-122.3, 47.6), city="seattle")
    assert (sea.city, sea.timezone, sea.timezone_from) == (
        "seattle",
        "America/Los_Angeles",
        "--city seattle",
    )
    assert [d.isoformat() for d in sea.date_window] == ["2021-01-01", "2021-12-31"]
    berlin = city_settings(name="x", centre=(-122.3, 47.6), tz="Europe/Berlin")
    assert berlin.timezone == "Europe/Berlin" and berlin.city == "x"
    with pytest.raises(CitySettingsError, match="no civil time zone .* pass --tz"):
        city_settings(name="x", centre=(-30.0, 0.0))  # mid-Atlantic
    with pytest.raises(CitySettingsError, match="--dates '2024-12-31:2024-01-01'"):
        parse_dates("2024-12-31:2024-01-01")
