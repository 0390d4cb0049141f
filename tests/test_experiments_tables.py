"""An experiment's tables and claims from evaluation rows (experiments/study_tables.py),
on rows made by hand so that every number is known."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import pytest

from experiments import study_config
from experiments.agent_runs import noise_overrides
from experiments.study_tables import analyse
from patrol_sim.telemetry import TelemetryConfig


def _row(policy: str, episode: int, reward: float, *, city: str = "a", trained_on: str = "",
         noise: float = 1.0) -> dict[str, Any]:  # fmt: skip
    algo, _, seed = policy.partition("-seed")
    metrics = {"reward": reward, "risk_covered": 1.0, "risk_covered_per_km": 0.1,
               "intercepted": 0, "idleness_top_worst_min": 60.0, "km": 10.0, "fuel_l": 1.0}  # fmt: skip
    return {"trained_on": trained_on or city, "scenario": city, "traffic": "none", "noise": noise,
            "forecaster": "scenario", "algo": algo, "run_seed": seed, "policy": policy,
            "episode": episode, **metrics}  # fmt: skip


def _config(tmp_path: Path, text: str) -> study_config.StudyConfig:
    path = tmp_path / "x.yaml"
    path.write_text(
        text + "budgets:\n  paper: {seeds: 2, shifts: 1, episodes: 3, cities: {a: {}}}\n"
    )
    return study_config.load(path)


def test_the_paired_test_and_the_claim_at_the_paper_budget(tmp_path: Path) -> None:
    """PPO 2 above DDQN on every shift but one (+1, +2, +3 per shift, seeds averaged)."""
    cfg = _config(tmp_path, "title: t\nanalysis: compare\nalgos: [ddqn, ppo]\nheuristics: [random]\n"
                  "compare: ['ppo:ddqn']\nclaims:\n  - {claim: c, study: s, check: {better: ppo, "
                  "worse: ddqn}}\n")  # fmt: skip
    rows = [_row(f"ddqn-seed{s}", e, 10.0 + s) for s in (0, 1) for e in range(3)]
    rows += [_row(f"ppo-seed{s}", e, 10.0 + s + e + 1) for s in (0, 1) for e in range(3)]
    rows += [_row("random", e, 0.0) for e in range(3)]
    _, claims, _ = analyse(cfg, "paper", rows, tmp_path)
    md = (tmp_path / "table.md").read_text()
    assert "| a | ppo − ddqn | 3 | 3.46 (2) |" in md  # mean 2, SD 1: t = 2/(1/√3)
    assert (
        claims[0].measured.startswith("a: t(2) = 3.46, p = 0.074")
        and claims[0].verdict == "disagrees"
    )
    _, quick, _ = analyse(cfg, "quick", rows, tmp_path)
    assert quick[0].verdict == "not comparable"
    with (tmp_path / "table.csv").open() as fh:
        table = {r["policy"]: r for r in csv.DictReader(fh)}
    assert float(table["ppo"]["reward"]) == pytest.approx(12.5)  # seed means 12 and 13
    assert table["ppo"]["seeds"] == "2" and table["random"]["seeds"] == "0"


def test_retention_both_ways_and_its_claim(tmp_path: Path) -> None:
    """On city b: random 0, native 10, from a 8 -> 80 %; naive 80 % too. On a: random −10,
    native −2, from b −6 -> 50 %, the naive ratio 300 %."""
    cfg = _config(tmp_path, "title: t\nanalysis: cross-city\nalgos: [ppo]\nheuristics: [random]\n"
                  "claims:\n  - {claim: c, study: '80 %', check: {algo: ppo, retention: 0.8, "
                  "from: a, to: b}}\n")  # fmt: skip
    rows = []
    for e in range(3):
        rows += [_row("random", e, 0.0, city="b"), _row("random", e, -10.0, city="a")]
        for s in (0, 1):
            rows += [_row(f"ppo-seed{s}", e, 10.0, city="b"), _row(f"ppo-seed{s}", e, -2.0, city="a"),
                     _row(f"ppo-seed{s}", e, 8.0, city="b", trained_on="a"),
                     _row(f"ppo-seed{s}", e, -6.0, city="a", trained_on="b")]  # fmt: skip
    _, claims, notes = analyse(cfg, "paper", rows, tmp_path)
    md = (tmp_path / "table.md").read_text()
    assert "| a → b | ppo | 80.0 % [80.0, 80.0] | 80.0 % [80.0, 80.0] | 8.0 | 10.0 | 0.0 |" in md
    assert (
        "| b → a | ppo | 50.0 % [50.0, 50.0] | 300.0 % [300.0, 300.0] | -6.0 | -2.0 | -10.0 |" in md
    )
    assert "## b, trained on a" in md
    assert (claims[0].measured, claims[0].verdict) == ("80.0 % [80.0, 80.0]", "agrees")
    assert notes == []


def test_the_noise_table_and_the_most_resilient_learner(tmp_path: Path) -> None:
    cfg = _config(tmp_path, "title: t\nanalysis: noise\nalgos: [ddqn, ppo]\nheuristics: [random]\n"
                  "noise: [1, 4]\nclaims:\n  - {claim: c, study: s, check: {most_resilient: ppo}}\n")  # fmt: skip
    rows = [_row("random", e, 1.0, noise=n) for e in range(3) for n in (1.0, 4.0)]
    for s in (0, 1):
        for e in range(3):
            rows += [_row(f"ddqn-seed{s}", e, 10.0), _row(f"ddqn-seed{s}", e, 5.0 + e, noise=4.0),
                     _row(f"ppo-seed{s}", e, 10.0), _row(f"ppo-seed{s}", e, 9.0, noise=4.0)]  # fmt: skip
    _, claims, _ = analyse(cfg, "paper", rows, tmp_path)
    md = (tmp_path / "table.md").read_text()
    # DDQN: −5, −4, −3 (mean −4, SD 1: CI −4 ± 4.303/√3, t(2) = −6.93); PPO: −1 every shift
    assert "| a | ddqn | 10.0 | 6.0 | -4.0 [-6.5, -1.5] | 0.02 |" in md
    assert "| a | ppo | 10.0 | 9.0 | -1.0 [-1.0, -1.0] | 0 |" in md
    assert "| a | random | 1.0 | 1.0 | +0.0 [+0.0, +0.0] | 1 |" in md
    assert "## a, telemetry noise × 4" in md
    assert claims[0].verdict == "agrees" and "most resilient ppo" in claims[0].measured


def test_noise_scales_every_channel_of_the_default_telemetry() -> None:
    base, noisy = TelemetryConfig(), noise_overrides(4.0)["telemetry"]
    assert noisy.gnss_noise == 4 * base.gnss_noise and noisy.visual_noise == 4 * base.visual_noise
    assert noisy.speed_noise == 4 * base.speed_noise
    assert noisy.gnss_risk_noise == 4 * base.gnss_risk_noise and noisy.gnss_base == base.gnss_base
    assert noise_overrides(None) == {}
    with pytest.raises(ValueError, match="--noise must be a factor of at least 0"):
        noise_overrides(-1)
