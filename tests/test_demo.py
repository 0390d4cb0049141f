"""`patrol demo run` (what `make run` calls), end to end: slow, CI runs `make run` itself."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from browser_kit import check_page, find_or_install_chromium


@pytest.mark.slow
def test_demo_writes_metrics_maps_and_report(tmp_path: Path) -> None:
    res = subprocess.run(
        [sys.executable, "-m", "experiments.cli", "demo", "run", "--runs-dir", str(tmp_path / "runs"),
         "--build-dir", str(tmp_path / "build")],
        capture_output=True, text=True, check=False, timeout=900,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]
    out = tmp_path / "runs" / "demo"
    rows = json.loads((out / "metrics.json").read_text())
    assert {r["policy"] for r in rows} == {"greedy", "idleness", "fixed-loop", "random", "ddqn"}
    assert all(r["sim_hours"] == pytest.approx(8.0, abs=0.01) for r in rows)
    assert len(rows) == 5 * 3 and len({r["date"] for r in rows}) == 3  # 3 shifts a policy
    for policy in ("greedy", "idleness", "fixed-loop", "random", "ddqn"):
        assert (out / f"path_{policy}.png").stat().st_size > 10_000
    page = (out / "index.html").read_text()
    assert "path_greedy.png" in page and "<table>" in page and "http" not in page
    assert "risk covered per shift" in page and " ±\u00a0" in page
    seen = check_page(find_or_install_chromium(), out / "index.html")
    assert seen.errors == [] and len(seen.images) == 7 and all(seen.images.values())
    assert seen.too_wide == [] and seen.scroll_width <= seen.page_width
    risk = tmp_path / "build" / "scenarios" / "synthetic" / "risk" / "risk_summary.json"
    assert risk.exists()  # the risk tables came from the incident pipeline
    assert (out / "ddqn" / "learning_curve.png").is_file() and (
        out / "ddqn" / "policy.pt"
    ).is_file()
