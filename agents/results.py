"""The result table (mean ± 95 % CI per policy) and the learning curves.

A trained algorithm's uncertainty is over independently trained seeds: each
seed's mean over the (paired) evaluation episodes is one sample, and the CI is
Student's t over those seeds, as the study reports. A heuristic has no
training seed, and one trained seed shows no spread between seeds: their CI is
over the evaluation episodes. Each row says which (``ci_over``).
"""

from __future__ import annotations

import csv
import math
import re
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import stats

TABLE_METRICS = [
    ("reward", "reward"),
    ("risk_covered", "risk covered / shift"),
    ("risk_covered_per_km", "risk covered / km"),
    ("intercepted", "intercepted"),
    ("idleness_top_worst_min", "worst idleness (min)"),
    ("km", "km"),
    ("fuel_l", "fuel (l)"),
]
_SEEDED = re.compile(r"^(?P<algo>.+)-seed(?P<seed>\d+)$")


def mean_ci(values: list[float], level: float = 0.95) -> tuple[float, float]:
    """Mean and the half-width of its Student-t confidence interval (0 for one value)."""
    a = np.asarray(values, dtype=float)
    if a.size < 2:
        return float(a.mean()), 0.0
    half = stats.t.ppf(0.5 + level / 2, a.size - 1) * a.std(ddof=1) / math.sqrt(a.size)
    return float(a.mean()), float(half)


def read_rows(eval_dirs: list[Path]) -> list[dict[str, str]]:
    rows: list[dict[str, str]] = []
    for d in eval_dirs:
        path = d / "episodes.csv"
        if not path.is_file():
            raise FileNotFoundError(f"{path} does not exist: run `patrol agents evaluate` first")
        with path.open(newline="") as fh:
            rows += list(csv.DictReader(fh))
    return rows


@dataclass
class Summary:
    """One algorithm or heuristic: how many seeds and episodes, mean ± CI half-width per metric."""

    policy: str
    seeds: int  # 0 for a heuristic
    episodes: int
    stats: dict[str, tuple[float, float]]
    ci_over: str  # "seeds" (two or more trained seeds) or "episodes"

    @property
    def ci_label(self) -> str:
        """What the row's CI is over, with its sample size: ``3 seeds``, ``20 episodes``."""
        n = self.seeds if self.ci_over == "seeds" else self.episodes
        return f"{n} {self.ci_over}"


def summarise(rows: list[dict[str, str]], *, episodes: int | None = None) -> list[Summary]:
    """One line per algorithm (``<algo>-seed<s>`` policies pooled) or heuristic, best reward first.

    ``episodes``: use only the first ``episodes`` of the set (to compare on the same ones).
    """
    groups: dict[str, dict[str, list[dict[str, str]]]] = defaultdict(lambda: defaultdict(list))
    for r in rows:
        if episodes is not None and int(r["episode"]) >= episodes:
            continue
        m = _SEEDED.match(r["policy"])
        algo, unit = (m["algo"], m["seed"]) if m else (r["policy"], f"episode-{r['episode']}")
        groups[algo][unit].append(r)
    lines = []
    for algo, by_unit in groups.items():
        trained = bool(_SEEDED.match(next(iter(by_unit.values()))[0]["policy"]))
        n_rows = sum(map(len, by_unit.values()))
        seeds = len(by_unit) if trained else 0
        # one sample per seed (its episode mean); one seed alone: one sample per episode
        samples = (
            list(by_unit.values()) if seeds != 1 else [[r] for rs in by_unit.values() for r in rs]
        )
        stats = {
            key: mean_ci([float(np.mean([float(r[key]) for r in rs])) for rs in samples])
            for key, _ in TABLE_METRICS
        }
        ci_over = "seeds" if seeds >= 2 else "episodes"
        lines.append(Summary(algo, seeds, n_rows // (seeds or 1), stats, ci_over))
    lines.sort(key=lambda ln: -ln.stats["reward"][0])
    return lines


def result_table(eval_dirs: list[Path], out: Path, *, episodes: int | None = None) -> list[Path]:
    """Write ``table.md`` and ``table.csv`` (mean and CI half-width per metric)."""
    lines = summarise(read_rows(eval_dirs), episodes=episodes)
    out.mkdir(parents=True, exist_ok=True)
    head = ["policy", "seeds", "episodes", "CI over", *[label for _, label in TABLE_METRICS]]
    md = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for ln in lines:
        cells = [ln.policy, str(ln.seeds or "—"), str(ln.episodes), ln.ci_label]
        cells += [_pm(*ln.stats[k]) for k, _ in TABLE_METRICS]
        md.append("| " + " | ".join(cells) + " |")
    note = (
        '\nMean ± 95 % CI (Student t) over what the row\'s "CI over" names: a trained '
        "algorithm's independently trained seeds (each seed's mean over the paired evaluation "
        "episodes) when it has two or more; else the evaluation episodes (a heuristic, seeds "
        "—, or a single trained seed, whose CI shows the episodes' spread, not the seeds').\n"
    )
    md_path = out / "table.md"
    md_path.write_text("\n".join(md) + "\n" + note)
    csv_path = out / "table.csv"
    with csv_path.open("w", newline="") as fh:
        w = csv.writer(fh)
        cols = [f"{k}{s}" for k, _ in TABLE_METRICS for s in ("", "_ci95")]
        w.writerow(["policy", "seeds", "episodes", "ci_over", *cols])
        for ln in lines:
            values = [x for k, _ in TABLE_METRICS for x in ln.stats[k]]
            w.writerow([ln.policy, ln.seeds, ln.episodes, ln.ci_over, *values])
    return [md_path, csv_path]


PAIRED_METRICS = ("reward", "risk_covered", "intercepted")


@dataclass
class Paired:
    """``a`` − ``b`` on the episodes both drove: mean ± 95 % CI half-width, p and its test.

    The paired t-test is undefined when the difference is the same on every
    episode (no spread: t = 0/0 or ±∞, and scipy says nan). Then: ``identical``
    when it is zero (p = 1, the policies did the same), else the exact two-sided
    sign test, p = 2 · 2⁻ⁿ (all n episodes fell on one side), ``sign``.
    """

    a: str
    b: str
    episodes: int
    diff: dict[str, tuple[float, float, float]]  # metric -> (mean, half-width, p)
    test: dict[str, str]  # metric -> "t" | "sign" | "identical"


def per_episode(rows: list[dict[str, str]], policy: str, key: str) -> dict[int, float]:
    """Episode -> ``key`` of a heuristic, or of an algorithm averaged over its trained seeds."""
    values: dict[int, list[float]] = defaultdict(list)
    for r in rows:
        m = _SEEDED.match(r["policy"])
        if (m["algo"] if m else r["policy"]) == policy:
            values[int(r["episode"])].append(float(r[key]))
    if not values:
        raise ValueError(f"no evaluation rows of {policy!r} to compare")
    return {k: float(np.mean(v)) for k, v in values.items()}


def paired(rows: list[dict[str, str]], a: str, b: str, *, episodes: int | None = None) -> Paired:
    """Paired comparison of two policies over their common episodes (per-episode seed means)."""
    diff, test = {}, {}
    n = 0
    for key in PAIRED_METRICS:
        va, vb = per_episode(rows, a, key), per_episode(rows, b, key)
        common = sorted(k for k in va.keys() & vb.keys() if episodes is None or k < episodes)
        if len(common) < 2:
            raise ValueError(f"{a} and {b} share {len(common)} episodes: too few to pair")
        d = np.array([va[k] - vb[k] for k in common])
        mean, half = mean_ci(list(d))
        n = len(common)
        if np.all(d == d[0]):  # no spread: the t-test is undefined
            p, test[key] = (1.0, "identical") if d[0] == 0 else (2.0 * 0.5**n, "sign")
        else:
            p = float(stats.ttest_rel([va[k] for k in common], [vb[k] for k in common]).pvalue)
            test[key] = "t"
        diff[key] = (mean, half, p)
    return Paired(a, b, n, diff, test)


def paired_table(rows: list[dict[str, str]], pairs: list[tuple[str, str]], out: Path,
                 *, episodes: int | None = None) -> Path:  # fmt: skip
    """Write ``paired.md``: each pair's difference ± 95 % CI and paired-t p per metric."""
    head = ["a − b", "episodes", *[f"{k} (p)" for k in PAIRED_METRICS]]
    md = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for a, b in pairs:
        c = paired(rows, a, b, episodes=episodes)
        cells = [f"{a} − {b}", str(c.episodes)]
        cells += [_paired_cell(*c.diff[k], c.test[k]) for k in PAIRED_METRICS]
        md.append("| " + " | ".join(cells) + " |")
    note = (
        "\nPaired over the episodes both policies drove: per episode, an algorithm's value is "
        "the mean over its trained seeds; difference ± 95 % CI (Student t), p of the paired "
        't-test. A difference that is the same on every episode has no t-test: "identical" '
        "when it is 0, else p of the exact sign test (2 · 2⁻ⁿ over n episodes).\n"
    )
    path = out / "paired.md"
    out.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(md) + "\n" + note)
    return path


def _paired_cell(mean: float, half: float, p: float, test: str) -> str:
    if test == "identical":
        return "identical"
    return f"{_pm(mean, half)} (p = {p:.2g}{', sign test' if test == 'sign' else ''})"


def _pm(mean: float, half: float) -> str:
    digits = 1 if abs(mean) >= 10 else 3
    return f"{mean:.{digits}f} ± {half:.{digits}f}"


def learning_curves(
    train_dirs: list[Path], out: Path, *, eval_dirs: list[Path] | None = None, window: int = 5
) -> Path:
    """Training-shift reward per algorithm (mean over seeds, band: min–max), heuristics as lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves: dict[str, list[np.ndarray]] = defaultdict(list)
    for d in train_dirs:
        with (d / "episodes.csv").open(newline="") as fh:
            reward = np.array([float(r["reward"]) for r in csv.DictReader(fh)])
        if reward.size == 0:
            continue
        m = _SEEDED.match(d.name)
        algo = m["algo"] if m else d.name
        kernel = np.ones(min(window, reward.size)) / min(window, reward.size)
        curves[algo].append(np.convolve(reward, kernel, mode="valid"))
    fig, ax = plt.subplots(figsize=(8, 5), dpi=110)
    for algo, runs in sorted(curves.items()):
        n = min(map(len, runs))
        a = np.stack([r[:n] for r in runs])
        x = np.arange(n) + min(window, n)
        line = ax.plot(x, a.mean(0), label=f"{algo} ({len(runs)} seeds)")[0]
        ax.fill_between(x, a.min(0), a.max(0), color=line.get_color(), alpha=0.15)
    heuristics = [ln for ln in summarise(read_rows(eval_dirs)) if not ln.seeds] if eval_dirs else []
    for ln in heuristics:
        mean = ln.stats["reward"][0]
        ax.axhline(mean, ls="--", lw=1, color="grey")
        ax.text(0.99, mean, ln.policy, transform=ax.get_yaxis_transform(), ha="right",
                va="bottom", fontsize=7, color="grey")  # fmt: skip
    ax.set_xlabel("training shift")
    ax.set_ylabel(f"shift reward (moving mean of {window}, exploring)")
    dashed = "; dashed: heuristics on the held-out evaluation shifts" if heuristics else ""
    ax.set_title("Learning curves" + dashed)
    ax.legend(fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out
