"""The `patrol sim run` entry point in a subprocess, as a user calls it."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import yaml


def test_sim_run_writes_metrics_maps_and_run_info(synthetic_build: Path, tmp_path: Path) -> None:
    res = subprocess.run(
        [sys.executable, "-m", "experiments.cli", "sim", "run", "--scenario", str(synthetic_build),
         "--policy", "random", "fixed-loop", "--episodes", "2", "--seed", "3", "--no-background",
         "--shift", "DAY", "--runs-dir", str(tmp_path), "--name", "smoke"],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    out = tmp_path / "smoke"
    with (out / "episodes.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [r["policy"] for r in rows] == ["random", "random", "fixed-loop", "fixed-loop"]
    assert {r["shift"] for r in rows} == {"DAY"}
    # the same seeds give both policies the same dates
    assert rows[0]["date"] == rows[2]["date"] and rows[1]["date"] == rows[3]["date"]
    assert (out / "path_random.png").stat().st_size > 10_000
    run = json.loads((out / "run.json").read_text())
    assert run["seed"] == 3 and "sumolib" in run["versions"]
    assert any(k.endswith("scenario.yaml") for k in run["inputs_sha256"])
    cfg = yaml.safe_load((out / "config.yaml").read_text())
    assert cfg["env"]["shift"] == "DAY"
