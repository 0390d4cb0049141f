"""The cities bench's per-process figures (experiments/bench/cities_bench.py): dc-city's
decisions/s and peak memory come from one fresh process per repeat."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from experiments.bench import cities_bench
from experiments.bench._common import BenchResult


@pytest.mark.slow
def test_big_city_figures_come_from_a_fresh_process_each(
    synthetic_build: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(cities_bench, "REPEATS", 2)
    res = BenchResult("cities")
    cities_bench.big_city(res, synthetic_build, "synthetic", "none")
    got = json.loads(res.write(tmp_path).read_text())["metrics"]
    dps, rss = got["decisions_per_s.synthetic.none"], got["peak_rss_mb.synthetic.none"]
    assert len(dps["repeats"]) == 2 and all(v > 10 for v in dps["repeats"])
    assert rss["unit"] == "MiB"
    # a process holding one env (sumolib's net, libsumo): well above an empty Python's
    # ~30 MiB, and in MiB, not the KiB that getrusage reports
    assert all(100 < v < 4000 for v in rss["repeats"]), rss
    assert all(v > 0 for v in got["start_s.synthetic.none"]["repeats"])


def test_a_scenario_recorded_for_another_shift_gets_the_day_shift_added(
    synthetic_build: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The real cities' experiments record EVENING only; the bench drives DAY. It records DAY
    beside it and keeps the EVENING recording as it was (an hour of DC's micro to redo)."""
    import shutil

    import pandas as pd

    from patrol_sim.traffic import META_FILE, SPEEDS_FILE, TRAFFIC_DIR, record_traffic

    folder = tmp_path / "scenarios" / "synthetic"
    shutil.copytree(synthetic_build, folder)
    record_traffic(folder, shifts=["EVENING"], hours=0.25)
    traffic = folder / TRAFFIC_DIR
    evening = pd.read_parquet(traffic / SPEEDS_FILE)
    monkeypatch.setitem(cities_bench.RECORD_HOURS, "synthetic", 0.25)
    assert cities_bench._ensure("synthetic", tmp_path, None) == folder
    meta = json.loads((traffic / META_FILE).read_text())
    assert sorted(meta["shifts"]) == ["DAY", "EVENING"]
    table = pd.read_parquet(traffic / SPEEDS_FILE)
    kept = table[table["shift"] == "EVENING"].reset_index(drop=True)
    pd.testing.assert_frame_equal(kept, evening)
    assert (table["shift"] == "DAY").any()
