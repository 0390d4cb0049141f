"""Ingest benchmark: runs/bench/ingest.json.

For all Seattle yearly files (~721 k rows) and for DC 2024: ``<case>_seconds``,
the wall time of the whole ingest (boundaries loaded, files read, parsed,
checked, joined, and ``incidents.parquet`` + quarantine + summary written);
its peak RSS; ``<case>_ingest_vs_csv_read`` = wall of ``ingest()`` (everything
but the Parquet writing, which is reported as ``<case>_write_seconds``) ÷ the
wall of a bare ``pyarrow.csv.read_csv`` of the same files; and
``<case>_with_write_vs_csv_read``, the same ratio with the writing included. Each measurement runs in a fresh child process (so peak RSS
is the ingest's own and no boundary cache is warm); each repeat measures the
bare read and the ingest back to back, and the ratio is taken per repeat;
medians of 5 repeats, spread given. The boundary index cache
(``forecasting.incidents.admin_join.cache_dir``) is warmed by one untimed run first, as
it is after a user's first ingest; that first run is reported as
``<case>_cold_cache_seconds``. ``<case>_boundaries_seconds`` is the part of the
ingest spent loading the boundary layers (a fixed cost, whatever the rows:
on DC 2024's 29 k rows it is larger than the whole CSV read).
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from experiments.bench._common import BenchResult
from experiments.paths import data_dir as resolve_data_dir

REPEATS = 5


def _child(
    mode: str, city: str, files: list[str], data: str, out: str, cache: str
) -> dict[str, Any]:
    import os

    cmd = [sys.executable, "-m", "experiments.bench.ingest_bench", mode, city, data, out, *files]
    env = {**os.environ, "PATROL_CACHE_DIR": cache}
    res = subprocess.run(cmd, capture_output=True, text=True, check=False, env=env)
    if res.returncode != 0:
        msg = f"ingest bench child failed ({' '.join(cmd[:5])} …): {res.stderr[-2000:]}"
        raise RuntimeError(msg)
    return json.loads(res.stdout.strip().splitlines()[-1])


def _measure(city: str, files: list[Path], data: Path) -> dict[str, Any]:
    names = [str(f) for f in files]
    ingest_s, bare_s, ratio, rss, summary = [], [], [], [], {}
    write_s, total_ratio, boundaries_s = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        out = str(Path(tmp) / "incidents.parquet")
        cache = str(Path(tmp) / "cache")
        cold = _child("ingest", city, names, str(data), out, cache)  # builds the boundary cache
        for _ in range(REPEATS):
            bare = _child("bare", city, names, str(data), out, cache)
            ing = _child("ingest", city, names, str(data), out, cache)
            bare_s.append(bare["seconds"])
            ingest_s.append(ing["seconds"])
            write_s.append(ing["write_seconds"])
            boundaries_s.append(ing["ingest_seconds"] - ing["summary"]["seconds"])
            rss.append(ing["peak_rss_mb"])
            ratio.append(ing["ingest_seconds"] / bare["seconds"])
            total_ratio.append(ing["seconds"] / bare["seconds"])
            summary = ing["summary"]
    return {
        "ingest_s": ingest_s,
        "bare_s": bare_s,
        "ratio": ratio,
        "total_ratio": total_ratio,
        "write_s": write_s,
        "boundaries_s": boundaries_s,
        "cold_s": cold["seconds"],
        "rss_mb": rss,
        "summary": summary,
    }


def run(*, runs_dir: str | Path, data_dir: str | Path | None) -> Path:
    data = resolve_data_dir(data_dir, required=True)
    assert data is not None
    bench = BenchResult("ingest")
    cases = {
        "seattle": sorted((data / "seattle" / "crime").glob("seattle_spd_crime_data_*.csv.gz")),
        "dc2024": [data / "dc" / "crime" / "dc_crime_incidents_2024.csv.gz"],
    }
    targets = {"seattle": ("<= 15", "<= 2048")}
    quarantine: dict[str, Any] = {}
    for name, files in cases.items():
        city = "dc" if name.startswith("dc") else "seattle"
        m = _measure(city, files, data)
        t_target, rss_target = targets.get(name, (None, None))
        bench.add(
            f"{name}_seconds",
            statistics.median(m["ingest_s"]),
            "s",
            target=t_target,
            repeats=m["ingest_s"],
        )
        bench.add(
            f"{name}_peak_rss", max(m["rss_mb"]), "MB", target=rss_target, repeats=m["rss_mb"]
        )
        bench.add(
            f"{name}_ingest_vs_csv_read",
            statistics.median(m["ratio"]),
            "ratio",
            target="<= 2.0",
            repeats=m["ratio"],
        )
        bench.add(
            f"{name}_csv_read_seconds", statistics.median(m["bare_s"]), "s", repeats=m["bare_s"]
        )
        bench.add(
            f"{name}_write_seconds", statistics.median(m["write_s"]), "s", repeats=m["write_s"]
        )
        bench.add(
            f"{name}_boundaries_seconds",
            statistics.median(m["boundaries_s"]),
            "s",
            repeats=m["boundaries_s"],
        )
        bench.add(
            f"{name}_with_write_vs_csv_read",
            statistics.median(m["total_ratio"]),
            "ratio",
            repeats=m["total_ratio"],
        )
        bench.add(f"{name}_cold_cache_seconds", m["cold_s"], "s")
        s = m["summary"]
        bench.add(f"{name}_rows_read", s["rows_read"], "rows")
        bench.add(f"{name}_rows_kept", s["rows_kept"], "rows")
        quarantine[name] = s["quarantined_by_reason"]
    out = bench.write(runs_dir)
    doc = json.loads(out.read_text())
    doc["quarantine_by_reason"] = quarantine
    out.write_text(json.dumps(doc, indent=2))
    return out


def _child_main(argv: list[str]) -> None:
    import resource
    import time

    mode, city, data, out, *files = argv
    if mode == "bare":
        import pyarrow.csv as pacsv

        t0 = time.perf_counter()
        for f in files:
            opts = pacsv.ParseOptions(delimiter="\t" if ".tsv" in f else ",")
            pacsv.read_csv(f, parse_options=opts)
        result: dict[str, Any] = {"seconds": time.perf_counter() - t0}
    else:
        import geopandas  # noqa: F401 - imports are not the ingest's work
        import shapely  # noqa: F401

        from forecasting.incidents.ingest import ingest, write_outputs

        t0 = time.perf_counter()
        res = ingest(city, files, data_dir=data)
        t1 = time.perf_counter()
        write_outputs(res, out)
        t2 = time.perf_counter()
        result = {
            "seconds": t2 - t0,
            "ingest_seconds": t1 - t0,
            "write_seconds": t2 - t1,
            "summary": res.summary,
        }
    result["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps(result))


if __name__ == "__main__":
    _child_main(sys.argv[1:])
