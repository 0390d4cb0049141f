"""The severity index: ordering, coverage of every offense in the shared files, the doc table."""

from __future__ import annotations

import re
from pathlib import Path

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pacsv
import pytest

from forecasting.incidents import severity as sev
from patrol_io.data_dir import REPO_ROOT


def test_homicide_and_sex_offenses_highest_petty_theft_lowest() -> None:
    crimes = [o for o in sev.NIBRS.values() if o.group != "not_a_crime"]
    top = max(o.severity for o in crimes)
    assert sev.NIBRS["09A"].severity == top == 10.0  # the top of the 0-10 scale
    assert all(sev.NIBRS[c].severity >= 9 for c in ("11A", "11B", "11C"))
    assert sorted(crimes, key=lambda o: -o.severity)[1].group == "sex_offense"
    low = min(o.severity for o in crimes)
    assert sev.NIBRS["23C"].severity == low  # shoplifting
    assert all(o.severity > 0 for o in crimes)
    # Violence above property of the same kind.
    assert sev.NIBRS["120"].severity > sev.NIBRS["220"].severity > sev.NIBRS["23H"].severity
    assert sev.NIBRS["13A"].severity > sev.NIBRS["13B"].severity > sev.NIBRS["13C"].severity


def test_dc_labels_map_to_the_same_scale() -> None:
    assert sev.dc_nibrs_code("HOMICIDE") == "09A"
    assert sev.dc_nibrs_code(" theft f/auto ") == "23F"
    assert sev.dc_nibrs_code("Assault with Dangerous Weapon") == "13A"
    assert sev.dc_nibrs_code("JAYWALKING") is None
    dc = {k: sev.NIBRS[v].severity for k, v in sev.DC_OFFENSE_TO_NIBRS.items()}
    assert max(dc, key=dc.get) == "HOMICIDE"
    assert dc["SEX ABUSE"] > dc["ASSAULT W/DANGEROUS WEAPON"] > dc["ROBBERY"] > dc["BURGLARY"]
    assert min(dc, key=dc.get) in ("THEFT/OTHER", "THEFT F/AUTO")


def test_codes_are_looked_up_normalised_and_unknown_ones_are_none() -> None:
    assert sev.offense(" 13a ") == sev.NIBRS["13A"]
    assert sev.offense("999") is None  # the ingest quarantines it (unknown_offense)


@pytest.mark.realdata
def test_every_offense_in_the_shared_files_has_a_severity(data: Path) -> None:
    root = data
    dc_labels: set[str] = set()
    for path in sorted((root / "dc" / "crime").glob("*.gz")):
        delim = "\t" if ".tsv" in path.name else ","
        t = pacsv.read_csv(
            path,
            parse_options=pacsv.ParseOptions(delimiter=delim),
            convert_options=pacsv.ConvertOptions(include_columns=["OFFENSE"]),
        )
        dc_labels |= set(pc.unique(t.column("OFFENSE")).to_pylist())
    assert len(dc_labels) == 9
    assert {
        lab: sev.dc_nibrs_code(lab) for lab in dc_labels if sev.dc_nibrs_code(lab) is None
    } == {}
    codes: set[str] = set()
    for path in sorted((root / "seattle" / "crime").glob("*.csv.gz")):
        t = pacsv.read_csv(
            path,
            convert_options=pacsv.ConvertOptions(
                include_columns=["Offense Code"], column_types={"Offense Code": pa.string()}
            ),
        )
        codes |= set(pc.unique(t.column("Offense Code")).to_pylist())
    missing = sorted(c for c in codes if sev.offense(c) is None)
    assert missing == []
    assert len(codes) >= 55


def test_docs_table_matches_the_code() -> None:
    text = (Path(REPO_ROOT) / "docs" / "severity.md").read_text()
    rows = re.findall(r"^\| (\w{3}) \| ([^|]+) \| (\w+) \| ([\d.]+) \|", text, flags=re.M)
    documented = {code: (group, float(s)) for code, _label, group, s in rows}
    in_code = {c: (o.group, o.severity) for c, o in sev.NIBRS.items()}
    assert documented == in_code
