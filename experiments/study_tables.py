"""An experiment's tables and its claims, from the rows of its ``episodes.csv``.

Every table is mean ± 95 % CI per policy (``agents.results.summarise``: over
trained seeds for a learner, over the episodes for a heuristic), one block per
city (and noise level, and training city); then what the analysis adds:

- ``compare``: the paired t-test of each ``A:B`` pair on the same saved shifts
  (per shift, a learner's value is the mean over its seeds), ``experiments.stats.paired_t``;
- ``cross-city``: retention per algorithm and direction, with the naive ratio;
- ``noise``: each policy's reward at the highest noise level minus its reward at
  level 1 (the telemetry it trained with), paired over the shifts;
- ``fairness``: the Gini policing index per zone layer and the low-income gap
  (``experiments.study_fairness``, from gpi.csv and fairness.csv).
- ``forecast-to-patrol``: per city, the steered heuristics and the best learner with
  each forecast's risk: the held-out incidents intercepted and the risk covered as the
  oracle measures it, and each source's share of the oracle's margin over uniform risk,
  (source − uniform) ÷ (oracle − uniform), with ``stats.retention``'s paired bootstrap.

A claim of the study is only judged ("agrees" / "disagrees") at the ``paper``
budget; a smaller budget's numbers are "not comparable".
"""

from __future__ import annotations

import csv
import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from agents.results import TABLE_METRICS, _pm, mean_ci, per_episode, summarise
from experiments import stats
from experiments.study_config import StudyConfig
from experiments.study_files import Claim

TABLE_MD, TABLE_CSV = "table.md", "table.csv"
PAPER = "paper"


def analyse(cfg: StudyConfig, budget: str, rows: list[dict[str, Any]],
            folder: Path) -> tuple[list[str], list[Claim], list[str]]:  # fmt: skip
    """Write table.md and table.csv; (the tables, the claims, notes) for summary.json."""
    group = ["scenario", "trained_on", "noise"]
    if cfg.analysis == "forecast-to-patrol":
        group.append("forecaster")
    blocks = _blocks(rows, group)
    md = [f"# {cfg.title}", "", f"Budget `{budget}`. Mean ± 95 % CI: learners over "
          "independently trained seeds (each seed's mean over the paired evaluation "
          "shifts), heuristics over the shifts.", ""]  # fmt: skip
    csv_rows = []
    for key, block in blocks.items():
        md += [f"## {_title(dict(zip(group, key, strict=True)))}", "", *_md_table(block), ""]
        for ln in summarise(block):
            values = {f"{k}{s}": x for k, _ in TABLE_METRICS
                      for s, x in zip(("", "_ci95"), ln.stats[k], strict=True)}  # fmt: skip
            csv_rows.append({**dict(zip(group, key, strict=True)), "policy": ln.policy,
                             "seeds": ln.seeds, "episodes": ln.episodes, **values})  # fmt: skip
    claims: list[Claim] = []
    notes: list[str] = []
    if cfg.analysis == "compare":
        md += _compare(cfg, budget, blocks, claims)
    elif cfg.analysis == "cross-city":
        md += _cross_city(cfg, budget, rows, claims, notes)
    elif cfg.analysis == "noise":
        md += _noise(cfg, budget, rows, claims)
    elif cfg.analysis == "fairness":
        from experiments.study_fairness import tables  # geopandas: only where it is measured

        md += tables(cfg, budget, folder, claims)
    elif cfg.analysis == "forecast-to-patrol":
        md += _forecast(cfg, budget, rows, claims, notes, folder)
    (folder / TABLE_MD).write_text("\n".join(md) + "\n")
    cols = [*group, "policy", "seeds", "episodes",
            *[f"{k}{s}" for k, _ in TABLE_METRICS for s in ("", "_ci95")]]  # fmt: skip
    with (folder / TABLE_CSV).open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        w.writerows(csv_rows)
    return [TABLE_MD], claims, notes


def _blocks(rows: list[dict[str, Any]], group: list[str]) -> dict[tuple, list[dict[str, Any]]]:
    out: dict[tuple, list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        out[tuple(r[k] for k in group)].append({k: str(v) for k, v in r.items()})
    return dict(sorted(out.items(), key=lambda kv: tuple(map(str, kv[0]))))


def _title(key: dict[str, Any]) -> str:
    t = key["scenario"]
    if key["trained_on"] != key["scenario"]:
        t += f", trained on {key['trained_on']}"
    if float(key["noise"]) != 1.0:
        t += f", telemetry noise × {float(key['noise']):g}"
    if key.get("forecaster", "scenario") != "scenario":
        t += f", risk from {key['forecaster']}"
    return t


def _md_table(rows: list[dict[str, Any]]) -> list[str]:
    head = ["policy", "seeds", "shifts", *[label for _, label in TABLE_METRICS]]
    md = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for ln in summarise(rows):
        cells = [ln.policy, str(ln.seeds or "—"), str(ln.episodes)]
        md.append("| " + " | ".join(cells + [_pm(*ln.stats[k]) for k, _ in TABLE_METRICS]) + " |")
    return md


def _shift_values(rows: list[dict[str, Any]], policy: str, key: str = "reward") -> dict[int, float]:
    return per_episode(rows, policy, key)


def _compare(cfg: StudyConfig, budget: str, blocks: dict[tuple, list[dict[str, Any]]],
             claims: list[Claim]) -> list[str]:  # fmt: skip
    md = ["## Paired t-tests (the same saved shifts)", "",
          "| city | a − b | shifts | reward: t (df) | p | mean difference [95 % CI] | d_z | "
          "risk covered / shift: difference [95 % CI] (p) | intercepted: difference [95 % CI] (p) |",
          "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    tests: dict[tuple[str, str, str], stats.PairedTest] = {}
    for (scenario, trained_on, noise), block in blocks.items():
        if trained_on != scenario or float(noise) != 1.0:
            continue
        for a, b in cfg.compare:
            missing = {a, b} - {str(r["algo"]) for r in block}
            if missing:  # a partial run's table (`--partial`): not evaluated yet
                md.append(f"| {scenario} | {a} − {b} | 0 | no rows of {', '.join(sorted(missing))}"
                          " yet ||||||")  # fmt: skip
                continue
            va, vb = _shift_values(block, a), _shift_values(block, b)
            common = sorted(va.keys() & vb.keys())
            if len(common) < 2:
                md.append(f"| {scenario} | {a} − {b} | {len(common)} | too few shifts to pair "
                          "||||||")  # fmt: skip
                continue
            t = stats.paired_t([va[k] for k in common], [vb[k] for k in common])
            tests[(scenario, a, b)] = t
            more = []
            for metric in ("risk_covered", "intercepted"):
                ma, mb = _shift_values(block, a, metric), _shift_values(block, b, metric)
                m = stats.paired_t([ma[k] for k in common], [mb[k] for k in common])
                more.append(f"{m.mean_diff:.3g} [{m.ci[0]:.3g}, {m.ci[1]:.3g}] ({m.p:.2g})")
            md.append(f"| {scenario} | {a} − {b} | {t.n} | {t.t:.2f} ({t.df}) | {t.p:.2g} | "
                      f"{t.mean_diff:.1f} [{t.ci[0]:.1f}, {t.ci[1]:.1f}] | {t.d_z:.2f} | "
                      f"{' | '.join(more)} |")  # fmt: skip
    md += ["", "Per shift, a learner's value is the mean over its trained seeds.", ""]
    for c in cfg.claims:
        a, b = c.check.get("better", ""), c.check.get("worse", "")
        found = {s: t for (s, x, y), t in tests.items() if (x, y) == (a, b)}
        measured = "; ".join(f"{s}: {t.line()}" for s, t in found.items()) or "not measured"
        verdict = "not comparable"
        if budget == PAPER and found:
            ok = all(t.p < 0.05 and t.mean_diff > 0 for t in found.values())
            verdict = "agrees" if ok else "disagrees"
        claims.append(Claim(c.claim, c.study, measured, verdict))  # type: ignore[arg-type]
    return md


def _matrix(rows: list[dict[str, Any]], algo: str, metric: str = "reward") -> np.ndarray:
    """[seeds × shifts] ``metric`` of one algorithm's rows (a heuristic: one seed)."""
    by_seed: dict[str, dict[int, float]] = defaultdict(dict)
    for r in rows:
        if r["algo"] == algo:
            by_seed[str(r["run_seed"])][int(r["episode"])] = float(r[metric])
    shifts = sorted(set.intersection(*(set(v) for v in by_seed.values()))) if by_seed else []
    return np.array([[v[k] for k in shifts] for _, v in sorted(by_seed.items())])


def _cross_city(cfg: StudyConfig, budget: str, rows: list[dict[str, Any]],
                claims: list[Claim], notes: list[str]) -> list[str]:  # fmt: skip
    md = ["## Retention: (R_transfer − R_random) ÷ (R_native − R_random)", "",
          "| trained on → evaluated on | algorithm | retention [95 % CI] | naive R_transfer ÷ "
          "R_native [95 % CI] | R_transfer | R_native | R_random |",
          "|---|---|---|---|---|---|---|"]  # fmt: skip
    cities = sorted({r["scenario"] for r in rows})
    if len(cities) < 2:
        notes.append("one city at this budget: every agent is native, no transfer is measured")
    found: dict[tuple[str, str, str], stats.Retention] = {}  # (algo, from, to)
    for target in cities:
        here = [r for r in rows if r["scenario"] == target and float(r["noise"]) == 1.0]
        native = [r for r in here if r["trained_on"] == target]
        rnd = _shift_values(native, "random")
        for source in cities:
            if source == target:
                continue
            moved = [r for r in here if r["trained_on"] == source]
            for algo in cfg.algos:
                t, n = _matrix(moved, algo), _matrix(native, algo)
                if t.size == 0 or n.size == 0:
                    continue
                shifts = sorted(rnd)[: t.shape[1]]
                ret = stats.retention(t, n, np.array([rnd[k] for k in shifts]))
                found[(algo, source, target)] = ret
                md.append(f"| {source} → {target} | {algo} | {_pct(ret.retention, ret.ci)} | "
                          f"{_pct(ret.naive, ret.naive_ci)} | {ret.r_transfer:.1f} | "
                          f"{ret.r_native:.1f} | {ret.r_random:.1f} |")  # fmt: skip
    md += ["", "Bootstrap CI over the seeds of both sides and the shifts (10 000 draws, "
           "seeded); the naive ratio misleads when rewards are negative or near random's.", ""]  # fmt: skip
    for c in cfg.claims:
        algo, value = c.check.get("algo", ""), float(c.check.get("retention", math.nan))
        got = [r for (a, src, dst), r in found.items() if a == algo
               and c.check.get("from", src) == src and c.check.get("to", dst) == dst]  # fmt: skip
        measured = "; ".join(_pct(r.retention, r.ci) for r in got) or "not measured"
        verdict = "not comparable"
        if budget == PAPER and got:
            inside = all(r.ci[0] <= value <= r.ci[1] for r in got)
            verdict = "agrees" if inside else "disagrees"
        claims.append(Claim(c.claim, c.study, measured, verdict))  # type: ignore[arg-type]
    return md


def _pct(x: float, ci: tuple[float, float]) -> str:
    return f"{100 * x:.1f} % [{100 * ci[0]:.1f}, {100 * ci[1]:.1f}]"


def _noise(cfg: StudyConfig, budget: str, rows: list[dict[str, Any]],
           claims: list[Claim]) -> list[str]:  # fmt: skip
    """Each policy's reward at the top noise level minus its reward at × 1, paired over the
    same shifts (a ratio would mislead: untrained agents' rewards are negative)."""
    top = max(cfg.noise_levels(budget))
    md = [f"## Reward at telemetry noise × {top:g} minus the reward at × 1 (paired shifts)", "",
          "| city | policy | reward × 1 | reward at the top level | change [95 % CI] | p |",
          "|---|---|---|---|---|---|"]  # fmt: skip
    change: dict[str, list[float]] = defaultdict(list)
    for city in sorted({r["scenario"] for r in rows}):
        here = [r for r in rows if r["scenario"] == city and r["trained_on"] == city]
        for policy in [*cfg.algos, *cfg.heuristics]:
            at = [_shift_values([r for r in here if float(r["noise"]) == lvl
                                 and r["algo"] == policy], policy)
                  if any(float(r["noise"]) == lvl and r["algo"] == policy for r in here) else {}
                  for lvl in (1.0, top)]  # fmt: skip
            common = sorted(at[0].keys() & at[1].keys())
            if len(common) < 2:
                continue
            t = stats.paired_t([at[1][k] for k in common], [at[0][k] for k in common])
            if policy in cfg.algos:
                change[policy].append(t.mean_diff)
            r1, rt = np.mean([at[0][k] for k in common]), np.mean([at[1][k] for k in common])
            md.append(f"| {city} | {policy} | {r1:.1f} | {rt:.1f} | {t.mean_diff:+.1f} "
                      f"[{t.ci[0]:+.1f}, {t.ci[1]:+.1f}] | {t.p:.2g} |")  # fmt: skip
    md += ["", "Per shift, a learner's reward is the mean over its trained seeds.", ""]
    md += _noise_trained(cfg, budget, rows)
    for c in cfg.claims:
        best = max(change, key=lambda a: float(np.mean(change[a])), default="")
        measured = (", ".join(f"{a} {float(np.mean(v)):+.1f}" for a, v in change.items())
                    + f": most resilient {best or 'none'}")  # fmt: skip
        verdict = "not comparable"
        if budget == PAPER and best:
            verdict = "agrees" if best == c.check.get("most_resilient") else "disagrees"
        claims.append(Claim(c.claim, c.study, measured, verdict))  # type: ignore[arg-type]
    return md


FORECAST_METRICS = (("intercepted", "held-out incidents intercepted"),
                    ("scored_risk_covered", "risk covered, as the oracle measures it"))  # fmt: skip


def _forecast(cfg: StudyConfig, budget: str, rows: list[dict[str, Any]], claims: list[Claim],
              notes: list[str], folder: Path) -> list[str]:  # fmt: skip
    """Per city and steered policy: each source's interceptions and oracle-scored risk, with
    the share of the oracle's margin; also written as ``forecast.csv``."""
    from experiments.study_forecasts import ORACLE, UNIFORM

    sources = list(cfg.forecast["sources"])
    md = ["## Forecast to patrol: the same held-out shifts, each source's risk steering", "",
          "Scored on the shifts' real incidents (intercepted) and on the risk covered as the "
          "oracle (a KDE of each shift's own incidents) measures it. Share of the oracle's "
          "margin = (source − uniform) ÷ (oracle − uniform), 95 % CI by a paired bootstrap over "
          "seeds and shifts (`stats.retention`). The per-source tables above measure risk "
          "covered under each source's own risk: compare sources by the oracle-scored column "
          "here.", "",
          "| city | policy | risk from | shifts | intercepted [95 % CI] | share of the "
          "oracle's margin | oracle-risk covered [95 % CI] | share of the oracle's margin |",
          "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    out_rows = []
    for city in sorted({r["scenario"] for r in rows}):
        here = [r for r in rows if r["scenario"] == city and r["forecaster"] != "scenario"]
        learner = next((a for a in cfg.algos if any(r["algo"] == a for r in here)), None)
        policies = [*cfg.forecast.get("steer", []), *([learner] if learner else [])]
        if learner:
            notes.append(f"{city}: {learner} is the best learner on the city's own risk (highest "
                         "mean held-out reward in the sweep): the one steered by each source")  # fmt: skip
        for policy in policies:
            mine = [r for r in here if r["algo"] == policy]
            by = {s: [r for r in mine if r["forecaster"] == s] for s in sources}
            if not all(by.values()):
                continue
            for source in sources:
                cells, line = [], {"scenario": city, "policy": policy, "forecaster": source}
                for metric, _ in FORECAST_METRICS:
                    m = _matrix(by[source], policy, metric)
                    seed_means = m.mean(axis=1)
                    mean, half = mean_ci(list(seed_means if m.shape[0] > 1 else m[0]))
                    share = _margin_share(by, policy, metric, source, ORACLE, UNIFORM)
                    cells += [f"{mean:.2f} ± {half:.2f}", share[0]]
                    line |= {metric: mean, f"{metric}_ci95": half, f"{metric}_share": share[1],
                             f"{metric}_share_lo": share[2], f"{metric}_share_hi": share[3]}  # fmt: skip
                line["shifts"] = int(_matrix(by[source], policy).shape[1])
                out_rows.append(line)
                md.append(f"| {city} | {policy} | {source} | {line['shifts']} | "
                          + " | ".join(cells) + " |")  # fmt: skip
    md += ["", "A learner's value is the mean over its trained seeds (each seed's mean over "
           "the shifts); a heuristic's the mean over the shifts.", ""]  # fmt: skip
    for c in cfg.claims:  # no study reports it: what was measured, never a verdict
        metric = str(c.check.get("metric", "scored_risk_covered"))
        got = [r for r in out_rows if r["policy"] == c.check.get("policy")
               and r["forecaster"] not in (ORACLE, UNIFORM)]  # fmt: skip
        measured = "; ".join(
            f"{r['scenario']} {r['forecaster']} {_pct(r[f'{metric}_share'], (r[f'{metric}_share_lo'], r[f'{metric}_share_hi']))}"
            for r in got) or "not measured"  # fmt: skip
        claims.append(Claim(c.claim, c.study, measured, "not comparable"))
    if budget != PAPER:
        notes.append("forecast-to-patrol at this budget is a pipeline check: few shifts, a "
                     "barely trained learner and a short ST-GCN training")  # fmt: skip
    cols = ["scenario", "policy", "forecaster", "shifts",
            *[f"{m}{s}" for m, _ in FORECAST_METRICS
              for s in ("", "_ci95", "_share", "_share_lo", "_share_hi")]]  # fmt: skip
    with (folder / FORECAST_CSV).open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        w.writerows(out_rows)
    return md


FORECAST_CSV = "forecast.csv"


def _margin_share(by: dict[str, list[dict[str, Any]]], policy: str, metric: str, source: str,
                  oracle: str, uniform: str) -> tuple[str, float, float, float]:  # fmt: skip
    """(cell, share, CI low, CI high) of ``source``'s share of the oracle's margin."""
    if source in (oracle, uniform):
        value = 1.0 if source == oracle else 0.0
        return f"{100 * value:.0f} % (by definition)", value, value, value
    s, o = _matrix(by[source], policy, metric), _matrix(by[oracle], policy, metric)
    u = _matrix(by[uniform], policy, metric).mean(axis=0)
    n = min(s.shape[1], o.shape[1], u.size)
    if n < 1 or float(o[:, :n].mean() - u[:n].mean()) <= 0.0:  # no margin to share
        return "— (the oracle does no better than uniform)", math.nan, math.nan, math.nan
    r = stats.retention(s[:, :n], o[:, :n], u[:n])
    return _pct(r.retention, r.ci), r.retention, r.ci[0], r.ci[1]


def _noise_trained(cfg: StudyConfig, budget: str, rows: list[dict[str, Any]]) -> list[str]:
    """Each learner trained at the level it is evaluated at against the one trained clean,
    both evaluated at that level on the same shifts (the budget's ``train_noise``)."""
    from experiments.study_config import noise_trained_name

    levels = cfg.budget(budget).train_noise
    if not levels:
        return [f"Not trained at a noise level at budget `{budget}`: every learner trained with "
                "the default telemetry (× 1).", ""]  # fmt: skip
    md = ["## Trained at the noise level it is evaluated at, minus trained at × 1 (paired shifts)",
          "", "| city | learner | level | trained × 1 | trained at the level | difference [95 % CI] | p |",
          "|---|---|---|---|---|---|---|"]  # fmt: skip
    for city in sorted({r["scenario"] for r in rows}):
        for level in levels:
            here = [r for r in rows if r["scenario"] == city and r["trained_on"] == city
                    and float(r["noise"]) == level]  # fmt: skip
            for algo in cfg.algos:
                noisy = noise_trained_name(algo, level)
                clean, trained = _shift_values(here, algo), _shift_values(here, noisy)
                common = sorted(clean.keys() & trained.keys())
                if len(common) < 2:
                    continue
                t = stats.paired_t([trained[k] for k in common], [clean[k] for k in common])
                md.append(f"| {city} | {algo} | × {level:g} | "
                          f"{np.mean([clean[k] for k in common]):.1f} | "
                          f"{np.mean([trained[k] for k in common]):.1f} | {t.mean_diff:+.1f} "
                          f"[{t.ci[0]:+.1f}, {t.ci[1]:+.1f}] | {t.p:.2g} |")  # fmt: skip
    return [*md, ""]
