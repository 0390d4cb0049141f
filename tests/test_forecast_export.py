"""Risk export: the zone_risk / edge_risk tables (docs/risk.md) from a fitted forecaster."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from testkit import grid_tensor

from forecasting.export import ExportError, export_risk
from forecasting.models.baselines import HourOfWeekAverage, history_view
from forecasting.models.mohler import MohlerGrid
from patrol_io.risk_tables import window_hours


def _tensor():
    rng = np.random.default_rng(4)
    counts = rng.poisson(0.05, size=(24 * 70, 6)).astype(np.float32)
    return grid_tensor(counts, n_cols=3, start="2024-10-01")  # crosses the November DST change


def _edge_zone(tensor) -> pd.DataFrame:
    rows = []
    rng = np.random.default_rng(0)
    for i, z in enumerate(tensor.zone_ids[:5]):  # zone 5 has no road: its risk goes nowhere
        w = rng.uniform(0.1, 1.0, size=i + 1)
        for k, share in enumerate(w / w.sum()):
            rows.append({"edge_id": f"e{i}_{k}", "zone_id": z, "share": float(share)})
    rows.append({"edge_id": "e0_0", "zone_id": tensor.zone_ids[1], "share": 0.0})  # shared edge
    ez = pd.DataFrame(rows)
    ez.loc[ez["zone_id"] == tensor.zone_ids[1], "share"] /= ez.loc[
        ez["zone_id"] == tensor.zone_ids[1], "share"
    ].sum()
    return ez


@pytest.mark.parametrize("model_cls", [HourOfWeekAverage, MohlerGrid])
def test_exported_edge_risk_sums_to_zone_risk(tmp_path, model_cls) -> None:
    tensor = _tensor()
    fit_end = np.flatnonzero(tensor.hours.hour == 0)[40]
    model = model_cls().fit(history_view(tensor, fit_end))
    ez = _edge_zone(tensor)
    paths = export_risk(
        model, tensor, start="2024-11-01", end="2024-11-07", edge_zone=ez, out_dir=tmp_path
    )
    zr = pd.read_parquet(paths["zone_risk"])
    er = pd.read_parquet(paths["edge_risk"])
    # the contract: columns, tz-aware local hours covering the window (DST day has 25 hours)
    assert list(zr.columns) == ["zone_id", "hour_start", "risk"]
    assert list(er.columns) == ["edge_id", "hour_start", "risk"]
    assert str(zr["hour_start"].dt.tz) == "America/New_York"
    want = window_hours("2024-11-01", "2024-11-07", "America/New_York")
    assert zr["hour_start"].nunique() == len(want) == 7 * 24 + 1 + 8
    assert (zr["risk"] >= 0).all()
    # edge risk of each hour = the risk of the zones that have edges (shares sum to 1)
    with_roads = set(ez["zone_id"])
    z_sum = zr[zr["zone_id"].isin(with_roads)].groupby("hour_start")["risk"].sum()
    e_sum = er.groupby("hour_start")["risk"].sum()
    pd.testing.assert_series_equal(e_sum.sort_index(), z_sum.sort_index(), check_names=False)
    # and per edge: Σ_z zone_risk · share
    h = want[30]
    zr_h = zr[zr["hour_start"] == h].set_index("zone_id")["risk"]
    e = ez[ez["edge_id"] == "e0_0"]
    expected = float((e["share"].to_numpy() * zr_h.loc[e["zone_id"]].to_numpy()).sum())
    got = float(er[(er["edge_id"] == "e0_0") & (er["hour_start"] == h)]["risk"].iloc[0])
    assert got == pytest.approx(expected)


def test_export_refuses_unknown_zones_and_windows_beyond_the_history(tmp_path) -> None:
    tensor = _tensor()
    model = HourOfWeekAverage().fit(tensor)
    ez = _edge_zone(tensor)
    bad = pd.concat([ez, pd.DataFrame([{"edge_id": "x", "zone_id": "nowhere", "share": 1.0}])])
    with pytest.raises(ExportError, match="nowhere"):
        export_risk(
            model, tensor, start="2024-11-01", end="2024-11-02", edge_zone=bad, out_dir=tmp_path
        )
    with pytest.raises(ExportError, match="no history"):
        export_risk(
            model, tensor, start="2024-12-20", end="2024-12-22", edge_zone=ez, out_dir=tmp_path
        )
    with pytest.raises(ExportError, match="28 days"):
        export_risk(
            model, tensor, start="2024-10-05", end="2024-10-06", edge_zone=ez, out_dir=tmp_path
        )


def test_export_cli_writes_the_scenario_risk_tables(tmp_path) -> None:
    """`patrol forecast export` on a scenario folder: reads edge_zone, writes the other two."""
    import subprocess
    import sys

    import yaml

    tensor = _tensor()
    tpath = tensor.save(tmp_path / "tensor.npz")
    sdir = tmp_path / "scen"
    (sdir / "risk").mkdir(parents=True)
    _edge_zone(tensor).to_parquet(sdir / "risk" / "edge_zone.parquet")
    spec = {
        "schema_version": 1,
        "name": "scen",
        "timezone": "America/New_York",
        "net": "scen.net.xml",
        "date_window": {"start": "2024-11-02", "end": "2024-11-04"},
        "risk": {
            "zone_risk": "risk/zone_risk.parquet",
            "edge_zone": "risk/edge_zone.parquet",
            "edge_risk": "risk/edge_risk.parquet",
        },
    }
    (sdir / "scenario.yaml").write_text(yaml.safe_dump(spec))
    cmd = [
        sys.executable,
        "-m",
        "experiments.cli",
        "forecast",
        "export",
        "--scenario",
        str(sdir),
        "--tensor",
        str(tpath),
        "--model",
        "mohler",
    ]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    zr = pd.read_parquet(sdir / "risk" / "zone_risk.parquet")
    er = pd.read_parquet(sdir / "risk" / "edge_risk.parquet")
    assert zr["hour_start"].min() == pd.Timestamp("2024-11-02", tz="America/New_York")
    assert len(er) == er["edge_id"].nunique() * zr["hour_start"].nunique()
    assert (sdir / "risk" / "forecast_export_run" / "run.json").is_file()
    # an unknown model name is refused by the parser, a missing checkpoint with a message
    res = subprocess.run(cmd[:-1] + ["stgcn"], capture_output=True, text=True, timeout=300)
    assert res.returncode == 2 and "--checkpoint" in res.stderr
