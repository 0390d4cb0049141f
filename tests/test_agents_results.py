"""The result table: CIs over trained seeds for learners, over episodes for heuristics; curves."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import pytest
from scipy import stats

from agents.results import TABLE_METRICS, learning_curves, paired, summarise
from experiments.patrol_runs import EPISODE_COLUMNS


def _write(folder: Path, rows: list[dict[str, object]]) -> Path:
    folder.mkdir(parents=True)
    with (folder / "episodes.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=EPISODE_COLUMNS, restval=0)
        w.writeheader()
        w.writerows(rows)
    return folder


def _rows() -> list[dict[str, object]]:
    rows: list[dict[str, object]] = []
    for seed, base in enumerate([10.0, 12.0, 14.0]):  # three trained seeds, two episodes each
        rows += [{"policy": f"ddqn-seed{seed}", "episode": k, "reward": base + k} for k in (0, 1)]
    rows += [{"policy": "idleness", "episode": k, "reward": r} for k, r in enumerate([5.0, 7.0])]
    return [{**r, **{m: r["reward"] for m, _ in TABLE_METRICS}} for r in rows]


def test_trained_seeds_and_heuristics_have_their_own_ci(tmp_path: Path) -> None:
    lines = {ln.policy: ln for ln in summarise(_rows())}
    ddqn, idle = lines["ddqn"], lines["idleness"]
    assert (ddqn.seeds, ddqn.episodes) == (3, 2) and (idle.seeds, idle.episodes) == (0, 2)
    # per-seed means 10.5, 12.5, 14.5: sd 2, t(0.975, 2) · 2 / √3
    mean, half = ddqn.stats["reward"]
    assert mean == pytest.approx(12.5)
    assert half == pytest.approx(stats.t.ppf(0.975, 2) * 2.0 / 3**0.5)
    mean, half = idle.stats["reward"]
    assert mean == pytest.approx(6.0)
    assert half == pytest.approx(stats.t.ppf(0.975, 1) * 2**0.5 / 2**0.5)
    first = {ln.policy: ln for ln in summarise(_rows(), episodes=1)}
    assert first["ddqn"].stats["reward"][0] == pytest.approx(12.0)


def test_table_command_writes_markdown_and_csv(tmp_path: Path) -> None:
    folder = _write(tmp_path / "eval", _rows())
    out = tmp_path / "table"
    res = subprocess.run([sys.executable, "-m", "experiments.cli", "agents", "table", "--eval",
                          str(folder), "--out", str(out)], capture_output=True, text=True,
                         timeout=120)  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]
    md = (out / "table.md").read_text().splitlines()
    assert md[2].startswith("| ddqn | 3 | 2 | 3 seeds | 12.5 ± ")  # best reward first
    assert md[3].startswith("| idleness | — | 2 | 2 episodes | 6.000 ± ")
    with (out / "table.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["policy"], r["ci_over"]) for r in rows] == [
        ("ddqn", "seeds"),
        ("idleness", "episodes"),
    ]


def test_a_single_trained_seed_has_its_ci_over_episodes_and_says_so(tmp_path: Path) -> None:
    """One seed has no spread between seeds: the row's CI is over its episodes, labelled so."""
    rows = [r for r in _rows() if r["policy"] in ("ddqn-seed1", "idleness")]
    ddqn = {ln.policy: ln for ln in summarise(rows)}["ddqn"]
    assert (ddqn.seeds, ddqn.episodes, ddqn.ci_over, ddqn.ci_label) == (1, 2, "episodes",
                                                                       "2 episodes")  # fmt: skip
    mean, half = ddqn.stats["reward"]  # episodes 12, 13
    assert mean == pytest.approx(12.5)
    assert half == pytest.approx(stats.t.ppf(0.975, 1) * 0.5**0.5 / 2**0.5)
    folder = _write(tmp_path / "eval", rows)
    res = subprocess.run([sys.executable, "-m", "experiments.cli", "agents", "table", "--eval",
                          str(folder), "--out", str(tmp_path / "t")], capture_output=True,
                         text=True, timeout=120)  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]
    md = (tmp_path / "t" / "table.md").read_text()
    assert "| ddqn | 1 | 2 | 2 episodes | 12.5 ± 6.4 |" in md
    assert "a single trained seed" in md


def test_a_constant_paired_difference_is_identical_or_a_sign_test(tmp_path: Path) -> None:
    """No spread in the differences: no nan p; "identical" for 0, the exact sign test else."""
    rows = [{"policy": p, "episode": str(k), "reward": str(r + k), "risk_covered": str(k),
             "intercepted": str(k)}
            for p, r in (("fixed-loop", 3.0), ("greedy", 5.0)) for k in range(4)]  # fmt: skip
    c = paired(rows, "greedy", "fixed-loop")
    assert c.test == {"reward": "sign", "risk_covered": "identical", "intercepted": "identical"}
    assert c.diff["reward"] == (2.0, 0.0, pytest.approx(2 * 0.5**4))
    assert c.diff["risk_covered"] == (0.0, 0.0, 1.0)
    folder = _write(tmp_path / "eval", rows)
    res = subprocess.run([sys.executable, "-m", "experiments.cli", "agents", "table", "--eval",
                          str(folder), "--out", str(tmp_path / "t"), "--compare",
                          "greedy:fixed-loop"], capture_output=True, text=True, timeout=120)  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]
    line = next(ln for ln in (tmp_path / "t" / "paired.md").read_text().splitlines()
                if ln.startswith("| greedy − fixed-loop"))  # fmt: skip
    assert line == ("| greedy − fixed-loop | 4 | 2.000 ± 0.000 (p = 0.12, sign test) "
                    "| identical | identical |")  # fmt: skip
    assert "nan" not in (tmp_path / "t" / "paired.md").read_text()


def test_paired_comparison_averages_seeds_per_episode(tmp_path: Path) -> None:
    rows = [{k: str(v) for k, v in r.items()} for r in _rows()]
    c = paired(rows, "ddqn", "idleness")
    # per episode, ddqn's seed mean: 12, 13; idleness: 5, 7 -> differences 7, 6
    mean, half, p = c.diff["reward"]
    assert c.episodes == 2 and mean == pytest.approx(6.5)
    assert half == pytest.approx(stats.t.ppf(0.975, 1) * 0.5**0.5 / 2**0.5)
    assert p == pytest.approx(stats.ttest_rel([12.0, 13.0], [5.0, 7.0]).pvalue)
    assert paired(rows, "ddqn", "idleness", episodes=2).diff == c.diff
    with pytest.raises(ValueError, match="too few to pair"):
        paired(rows, "ddqn", "idleness", episodes=1)
    with pytest.raises(ValueError, match="no evaluation rows of 'ppo'"):
        paired(rows, "ppo", "idleness")
    folder = _write(tmp_path / "eval", _rows())
    res = subprocess.run([sys.executable, "-m", "experiments.cli", "agents", "table", "--eval",
                          str(folder), "--out", str(tmp_path / "t"), "--compare",
                          "ddqn:idleness"], capture_output=True, text=True, timeout=120)  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]
    assert "| ddqn − idleness | 2 | 6.500 ± " in (tmp_path / "t" / "paired.md").read_text()


def test_learning_curves_title_names_dashed_heuristics_only_when_drawn(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from matplotlib.figure import Figure

    titles: list[str] = []
    save = Figure.savefig

    def spy(fig: Figure, *args: object, **kwargs: object) -> None:
        titles.append(fig.axes[0].get_title())
        save(fig, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", spy)
    train = _write(tmp_path / "ddqn-seed0", [{"reward": r} for r in (1.0, 2.0, 3.0)])
    with_idleness = _write(tmp_path / "eval", _rows())
    trained_only = _write(
        tmp_path / "eval-trained", [r for r in _rows() if r["policy"] != "idleness"]
    )
    for evals in ([with_idleness], [trained_only], None):
        learning_curves([train], tmp_path / "curves.png", eval_dirs=evals)
    assert "dashed: heuristics" in titles[0]
    assert titles[1:] == ["Learning curves", "Learning curves"]
