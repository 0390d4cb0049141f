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
