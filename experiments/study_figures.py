"""The study's figures, drawn from an experiment folder's CSVs (``experiments.study_files``).

One style for all of them (:data:`STYLE`: sized for the width of a page, 150 dpi),
every mean with its 95 % Student-t interval. A learner's interval is over its
independently trained seeds (each seed's mean over the evaluation shifts is one
sample), a heuristic's over the evaluation shifts, as in ``agents.results``.
:func:`figures_for` draws whatever the folder's files allow.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any, cast

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from cycler import cycler  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from agents.results import mean_ci  # noqa: E402
from experiments import study_files as sf  # noqa: E402

FIGURES_SUBDIR = "figures"
TAB10 = [plt.get_cmap("tab10")(i) for i in range(10)]
PAGE_WIDTH_IN = 7.0  # a page's text width; figures are drawn at it, so 9 pt stays 9 pt
STYLE: dict[str, Any] = {
    "figure.dpi": 150,
    "savefig.dpi": 150,
    "savefig.bbox": "tight",
    "font.size": 9,
    "axes.titlesize": 10,
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "axes.prop_cycle": cycler(color=TAB10),
}
# the metrics' names in words (a figure never shows a column key)
METRIC_WORDS = {
    "reward": "reward per shift",
    "risk_covered": "risk covered per shift",
    "risk_covered_per_km": "risk covered per km",
    "intercepted": "incidents intercepted",
    "incidents": "incidents",
    "idleness_top_avg_min": "mean idleness of top-risk roads (min)",
    "idleness_top_worst_min": "worst idleness of top-risk roads (min)",
    "km": "distance driven (km)",
    "fuel_l": "fuel used (l)",
    "decisions": "decisions",
    "wall_s": "wall time (s)",
}

# forecast-to-patrol: the scored metric in words, the sources from no forecast to the oracle
FORECAST_WORDS = {"intercepted": "held-out incidents intercepted",
                  "scored_risk_covered": "risk covered (oracle-scored)"}  # fmt: skip
SOURCE_ORDER = ["uniform", "hour_of_week", "long_term", "stgcn", "oracle"]


def page_style(**extra: Any) -> Any:
    """The figures' one style as a context (``extra``: rcParams that one figure changes)."""
    return plt.rc_context(cast(Any, {**STYLE, **extra}))


def _save(fig: plt.Figure, out: Path) -> Path:
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out


def _panels(n: int, *, height: float) -> tuple[plt.Figure, list[plt.Axes]]:
    cols = min(n, 2)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(PAGE_WIDTH_IN, height * rows), squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    return fig, list(axes.flat[:n])


def policy_means(episodes: pd.DataFrame, by: list[str], metric: str) -> pd.DataFrame:
    """Mean and 95 % CI half-width of ``metric`` per ``by`` group (columns mean, half, n).

    A group with several run seeds is a learner: one sample per seed (its mean over
    the episodes); a group with one run seed, a heuristic: one sample per episode.
    """
    out = []
    for key, g in episodes.groupby(by, sort=True, dropna=False):
        per_seed = g.groupby("run_seed")[metric].mean()
        values = per_seed if len(per_seed) > 1 else g[metric]
        mean, half = mean_ci([float(v) for v in values])
        keys = key if isinstance(key, tuple) else (key,)  # each key keeps its type
        out.append({**dict(zip(by, keys, strict=True)), "mean": mean,
                    "half": half, "n": len(values)})  # fmt: skip
    return pd.DataFrame(out)


def curve_band(curve: pd.DataFrame, *, window: int) -> tuple[np.ndarray, ...]:
    """(shift, mean, CI half-width) of one policy's curves.csv rows: each seed's reward
    smoothed by a moving mean of ``window`` shifts, then the Student-t CI over seeds."""
    wide = curve.pivot_table(index="shift", columns="seed", values="reward")
    smooth = wide.rolling(window, min_periods=1).mean()
    stats = [mean_ci(list(r.dropna())) for _, r in smooth.iterrows()]
    return smooth.index.to_numpy(), np.array([m for m, _ in stats]), np.array([h for _, h in stats])


def learning_curves(curves: pd.DataFrame, out: Path, *, window: int = 5) -> Path:
    """Reward per training shift per algorithm, mean over its seeds (the ``seed`` column)
    with the 95 % CI band; a panel per city."""
    scenarios = sorted(curves["scenario"].unique())
    with page_style():
        fig, axes = _panels(len(scenarios), height=3.0)
        for ax, scen in zip(axes, scenarios, strict=True):
            groups = list(curves[curves["scenario"] == scen].groupby("algo"))
            for k, (algo, g) in enumerate(groups):
                x, mean, half = curve_band(g, window=window)
                seeds = g["seed"].nunique()
                label = f"{algo} ({seeds} seed{'s' if seeds > 1 else ''})"
                if len(x) < 2:  # one training shift (the quick budget): points side by side
                    dodge = 0.1 * (k - (len(groups) - 1) / 2)
                    ax.errorbar(x + dodge, mean, yerr=half, fmt="o", capsize=3, label=label)
                    continue
                line = ax.plot(x, mean, lw=1.4, label=label)[0]
                ax.fill_between(x, mean - half, mean + half, color=line.get_color(), alpha=0.2)
            ax.set_title(scen)
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
            if len(x) < 2:
                ax.set_xticks(x)
                ax.set_xlim(x[0] - 0.5, x[0] + 0.5)
            ax.set_xlabel("training shift")
            ax.set_ylabel(f"reward (moving mean of {window})")
            ax.legend(loc="best")
        fig.tight_layout()
        return _save(fig, out)


def noise_curves(episodes: pd.DataFrame, out: Path) -> Path:
    """Reward and risk covered against the telemetry noise level, one line per algorithm or
    heuristic (a learner's CI over its seeds), noise on a log₂ axis; learners trained at a
    level (``<algo>-noise<L>``) are hollow markers at that level."""
    metrics = ["reward", "risk_covered"]
    scenarios = sorted(episodes["scenario"].unique())
    levels = sorted(float(x) for x in episodes["noise"].unique())
    names = sorted(episodes["algo"].astype(str).unique())
    markers = "osD^v<>pPX*h"
    with page_style():
        fig, axes = _panels(len(metrics) * len(scenarios), height=2.8)
        for i, (scen, metric) in enumerate((s, m) for s in scenarios for m in metrics):
            ax = axes[i]
            stats = policy_means(episodes[episodes["scenario"] == scen], ["algo", "noise"], metric)
            for algo, g in stats.groupby("algo"):
                g = g.sort_values("noise")
                at = names.index(str(algo))
                trained_noisy = "-noise" in str(algo)
                ax.errorbar(g["noise"], g["mean"], yerr=g["half"], marker=markers[at % 12], ms=4,
                            capsize=3, lw=0 if trained_noisy else 1.2, color=TAB10[at % 10],
                            mfc="none" if trained_noisy else TAB10[at % 10],
                            label=str(algo) if i == 0 else None)  # fmt: skip
            ax.set_xscale("log", base=2)
            ax.set_xticks(levels, [f"× {x:g}" for x in levels])
            ax.minorticks_off()
            ax.set_title(f"{scen}: {METRIC_WORDS[metric]}")
            ax.set_xlabel("telemetry noise (× 1: as trained)")
            ax.set_ylabel(METRIC_WORDS[metric])
        fig.tight_layout()
        fig.legend(loc="upper center", ncols=min(len(names), 5), bbox_to_anchor=(0.5, 0.0))
        return _save(fig, out)


def grouped_bars(
    stats: pd.DataFrame,
    out: Path,
    *,
    group: str,
    bar: str,
    ylabel: str,
    title: str,
    order: list[str] | None = None,
    groups: list[str] | None = None,
) -> Path:
    """Bars with 95 % CI whiskers: one cluster per ``group`` value (in ``groups``, else
    alphabetically), one bar per ``bar`` value (in ``order``, then alphabetically)."""
    groups = groups or sorted(stats[group].astype(str).unique())
    present = set(stats[bar].astype(str))
    bars = [b for b in order or [] if b in present] + sorted(present - set(order or []))
    width = 0.8 / len(bars)
    with page_style():
        fig, ax = plt.subplots(figsize=(PAGE_WIDTH_IN, 3.2))
        for k, b in enumerate(bars):
            sub = stats[stats[bar].astype(str) == b]
            sub = sub.set_index(sub[group].astype(str)).reindex(groups)
            x = np.arange(len(groups)) + (k - (len(bars) - 1) / 2) * width
            ax.bar(x, sub["mean"], width, yerr=sub["half"], capsize=3, label=b)
        tilt = len(groups) > 4  # long names under many clusters: tilted, ending at their tick
        ax.set_xticks(np.arange(len(groups)), groups, rotation=30 if tilt else 0,
                      ha="right" if tilt else "center", rotation_mode="anchor")  # fmt: skip
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        if len(bars) > 3:  # a row of entries under the axes, clear of the whiskers
            ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), ncols=len(bars))
        else:  # headroom above the tallest whisker, so that the legend covers no bar
            ax.set_ylim(top=ax.get_ylim()[1] * 1.2)
            ax.legend(loc="upper right", ncols=len(bars))
        ax.grid(axis="x", visible=False)
        fig.tight_layout()
        return _save(fig, out)


def policy_bars(rows: list[dict], out: Path, *, keys: list[str]) -> Path:
    """One panel per metric, one bar per policy: the mean over its episodes with a 95 % CI."""
    df = pd.DataFrame(rows)
    names = list(dict.fromkeys(df["policy"]))
    colours = TAB10
    with page_style():
        cols = min(len(keys), 3)
        fig, axes = plt.subplots(-(-len(keys) // cols), cols, squeeze=False,
                                 figsize=(PAGE_WIDTH_IN, 2.4 * -(-len(keys) // cols)))  # fmt: skip
        for ax in axes.flat[len(keys) :]:
            ax.set_visible(False)
        for ax, key in zip(axes.flat, keys, strict=False):
            stats = [mean_ci([float(v) for v in df.loc[df["policy"] == n, key].fillna(0.0)])
                     for n in names]  # fmt: skip
            ax.bar(names, [m for m, _ in stats], yerr=[h for _, h in stats], capsize=3,
                   color=colours[: len(names)])  # fmt: skip
            ax.set_title(METRIC_WORDS.get(key, key))
            ax.tick_params(axis="x", rotation=35)
            ax.grid(axis="x", visible=False)
        fig.tight_layout()
        return _save(fig, out)


def lorenz_points(crime_share: np.ndarray, patrol_share: np.ndarray) -> np.ndarray:
    """The Lorenz curve of patrol against crime: zones by patrol/crime ratio, cumulated.

    Returns [N+1, 2] (cumulative crime share, cumulative patrol share) from (0, 0);
    both shares are normalised to sum to 1. The diagonal is patrol in proportion to crime.
    """
    c = np.asarray(crime_share, dtype=float)
    p = np.asarray(patrol_share, dtype=float)
    ratio = np.where(c > 0, p / np.where(c > 0, c, 1.0), np.inf)
    order = np.argsort(ratio, kind="stable")
    cum_c = np.concatenate([[0.0], np.cumsum(c[order]) / max(c.sum(), 1e-12)])
    cum_p = np.concatenate([[0.0], np.cumsum(p[order]) / max(p.sum(), 1e-12)])
    return np.column_stack([cum_c, cum_p])


def lorenz_gini(points: np.ndarray) -> float:
    """1 − 2 × the area under a Lorenz curve (trapezoids): 0 on the diagonal."""
    return float(1.0 - 2.0 * np.trapezoid(points[:, 1], points[:, 0]))


def lorenz_curves(fairness: pd.DataFrame, out: Path) -> Path:
    """Cumulative patrol against cumulative crime, zones by patrol/crime; a panel per zoning."""
    panels = sorted(fairness.groupby(["scenario", "zone_kind"]).groups)
    with page_style():
        fig, axes = _panels(len(panels), height=3.2)
        for ax, (scen, kind) in zip(axes, panels, strict=True):
            sub = fairness[(fairness["scenario"] == scen) & (fairness["zone_kind"] == kind)]
            for policy, g in sub.groupby("policy"):
                shares = g.groupby("zone_id")[["crime_share", "patrol_share"]].mean()
                pts = lorenz_points(shares["crime_share"].to_numpy(),
                                    shares["patrol_share"].to_numpy())  # fmt: skip
                ax.plot(
                    pts[:, 0], pts[:, 1], lw=1.3, label=f"{policy} (GPI {lorenz_gini(pts):.2f})"
                )
            ax.plot([0, 1], [0, 1], color="grey", ls="--", lw=0.8, label="patrol ∝ crime")
            ax.set_aspect("equal")
            ax.set_xlim(0, 1)
            ax.set_ylim(0, 1)
            ax.set_title(f"{scen}: {kind}")
            ax.set_xlabel("cumulative share of crime")
            ax.set_ylabel("cumulative share of patrol")
            ax.legend(loc="upper left")
        fig.tight_layout()
        return _save(fig, out)


def zone_hour_heatmap(zone_hours: pd.DataFrame, out: Path, *, top: int = 30) -> Path:
    """Risk per zone and hour of day, the ``top`` riskiest zones; a panel per city."""
    scenarios = sorted(zone_hours["scenario"].unique())
    with page_style(**{"axes.grid": False}):
        fig, axes = _panels(len(scenarios), height=4.2)
        for ax, scen in zip(axes, scenarios, strict=True):
            wide = zone_hours[zone_hours["scenario"] == scen].pivot_table(
                index="zone_id", columns="hour", values="risk", fill_value=0.0
            )
            wide = wide.reindex(columns=range(24), fill_value=0.0)
            wide = wide.loc[wide.mean(axis=1).sort_values(ascending=False).index[:top]]
            im = ax.imshow(wide.to_numpy(), aspect="auto", cmap="magma_r", interpolation="nearest")
            ax.set_yticks(range(len(wide)), [str(z) for z in wide.index],
                          fontsize=6 if len(wide) > 15 else 8)  # fmt: skip
            ax.set_xticks(range(0, 24, 3))
            ax.set_xlabel("hour of day (local)")
            ax.set_ylabel(f"zone ({min(top, len(wide))} riskiest)")
            ax.set_title(f"{scen}: risk by zone and hour")
            fig.colorbar(im, ax=ax, label="expected incidents / hour", shrink=0.85)
        fig.tight_layout()
        return _save(fig, out)


def _segments(shapes: pd.Series) -> list[np.ndarray]:
    return [np.array([[float(v) for v in p.split()] for p in s.split(";")]) for s in shapes]


def kde_patrol_map(
    edges: pd.DataFrame, path: pd.DataFrame, incidents: pd.DataFrame, out: Path, *, title: str
) -> Path:
    """The study's Fig. 2/5: the crime KDE as a heatmap, the roads, a patrol path over it.

    The KDE is of every incident in ``incidents`` (all evaluated shifts of the city);
    the markers are those of the shift the path drove.
    """
    from scipy.stats import gaussian_kde

    segs = _segments(edges["shape"])
    xy = np.concatenate(segs)
    (x0, y0), (x1, y1) = xy.min(0), xy.max(0)
    with page_style(**{"axes.grid": False}):
        fig, ax = plt.subplots(figsize=(PAGE_WIDTH_IN, PAGE_WIDTH_IN * 0.8))
        pts = incidents[["x", "y"]].drop_duplicates().to_numpy().T
        if pts.shape[1] >= 3:
            gx, gy = np.meshgrid(np.linspace(x0, x1, 160), np.linspace(y0, y1, 160))
            dens = gaussian_kde(pts)(np.vstack([gx.ravel(), gy.ravel()])).reshape(gx.shape)
            im = ax.imshow(dens / dens.max(), extent=(x0, x1, y0, y1), origin="lower",
                           cmap="YlOrRd", alpha=0.85, zorder=0)  # fmt: skip
            fig.colorbar(im, ax=ax, shrink=0.7, label="crime density (KDE, peak = 1)")
        ax.add_collection(LineCollection(segs, colors="#555555", linewidths=0.5, zorder=1))
        if len(path) > 1:
            p = path[["x", "y"]].to_numpy()
            lc = LineCollection(list(np.stack([p[:-1], p[1:]], axis=1)), cmap="winter",
                                linewidths=1.6, zorder=3)  # fmt: skip
            lc.set_array(path["t_h"].to_numpy()[:-1])
            ax.add_collection(lc)
            fig.colorbar(lc, ax=ax, shrink=0.7, label="patrol path: hours into the shift")
        shift = incidents[(incidents["policy"] == path["policy"].iloc[0])
                          & (incidents["run_seed"] == path["run_seed"].iloc[0])
                          & (incidents["date"] == path["date"].iloc[0])]  # fmt: skip
        caught = shift["intercepted"].astype(str).str.lower() == "true"
        seen = shift.x.between(x0, x1) & shift.y.between(y0, y1)  # the replay reads the city's
        ax.scatter(shift.x[~caught], shift.y[~caught], marker="x", s=22, color="#b00000",
                   zorder=4, label=_count_label("incident missed", ~caught, seen))  # fmt: skip
        ax.scatter(shift.x[caught], shift.y[caught], marker="*", s=80, color="lime",
                   edgecolor="k", zorder=5, label=_count_label("incident intercepted", caught, seen))  # fmt: skip
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m, the network's projection)")
        ax.set_ylabel("y (m)")
        ax.set_title(title)
        ax.legend(loc="lower left", framealpha=0.9)
        fig.tight_layout()
        return _save(fig, out)


def _count_label(what: str, chosen: pd.Series, seen: pd.Series) -> str:
    """A marker's legend entry: how many, and how many of them lie beyond the map."""
    n, beyond = int(chosen.sum()), int((chosen & ~seen).sum())
    return f"{what} ({n}, {beyond} beyond the map)" if beyond else f"{what} ({n})"


def map_shift(paths: pd.DataFrame, episodes: pd.DataFrame | None, scenario: str) -> pd.DataFrame:
    """The recorded shift of one city to draw: the best-rewarded learner's, else any policy's.

    A recorded shift's policy is an ``algo`` of episodes.csv (``ddqn``, ``risk-tour``); a
    learner is one with a run seed there (a heuristic's is empty).
    """
    rec = paths[paths["scenario"] == scenario]
    policies = list(dict.fromkeys(rec["policy"]))
    if episodes is not None and not episodes.empty:
        ev = episodes[episodes["scenario"] == scenario]
        seeded = set(ev.loc[ev["run_seed"].notna(), "algo"])
        learned = [p for p in policies if p in seeded] or policies
        reward = ev[ev["algo"].isin(learned)].groupby("algo")["reward"].mean()
        policies = list(reward.sort_values(ascending=False).index) or policies
    first = rec[rec["policy"] == policies[0]].iloc[0]
    return rec[(rec["policy"] == first["policy"]) & (rec["run_seed"] == first["run_seed"])
               & (rec["date"] == first["date"])]  # fmt: skip


def figures_for(folder: str | Path) -> list[sf.Figure]:
    """Draw every figure the folder's CSVs allow into ``<folder>/figures/``; with captions."""
    folder = Path(folder)
    figs: list[sf.Figure] = []

    def draw(name: str, caption: str, plot: Callable[[Path], Path]) -> None:
        plot(folder / FIGURES_SUBDIR / name)
        figs.append(sf.Figure(path=f"{FIGURES_SUBDIR}/{name}", caption=caption))

    curves = sf.read_rows(folder, sf.CURVES_FILE)
    if curves is not None:
        draw("learning_curves.png", "Reward per training shift (moving mean of 5), mean over "
             "independently trained seeds, band: 95 % CI.", lambda p: learning_curves(curves, p))  # fmt: skip
    episodes = sf.read_rows(folder, sf.EPISODES_FILE)
    if episodes is not None:
        _episode_figures(episodes, draw)
    fairness = sf.read_rows(folder, sf.FAIRNESS_FILE)
    if fairness is not None and fairness["low_income"].isna().any():
        layers = fairness[fairness["low_income"].isna()]  # the GPI's layers, not the income ones
        draw("lorenz.png", "Lorenz curves: zones sorted by patrol share ÷ crime share, "
             "cumulative patrol against cumulative crime (each zone's shares averaged over "
             "seeds and shifts); GPI = 1 − 2 × the area under the curve, 0 on the diagonal "
             "(patrol in proportion to crime): the legend's is the averaged curve's, the "
             "table's the mean of each shift's.", lambda p: lorenz_curves(layers, p))  # fmt: skip
    zone_hours = sf.read_rows(folder, sf.ZONE_HOURS_FILE)
    if zone_hours is not None:
        draw("zone_hours.png", "Forecast risk per zone and hour of day (mean over the "
             "risk window), the 30 riskiest zones.", lambda p: zone_hour_heatmap(zone_hours, p))  # fmt: skip
    edges, paths = sf.read_rows(folder, sf.EDGES_FILE), sf.read_rows(folder, sf.PATHS_FILE)
    incidents = sf.read_rows(folder, sf.INCIDENTS_FILE)
    if edges is not None and paths is not None and incidents is not None:
        for scen in sorted(set(paths["scenario"]) & set(edges["scenario"])):
            shift = map_shift(paths, episodes, scen)
            policy, date = shift["policy"].iloc[0], shift["date"].iloc[0]
            title = f"{scen}: {policy} patrol, {date}, over the crime KDE"
            draw(f"patrol_map_{scen}.png", f"{scen}: crime density (KDE of the evaluated shifts' "
                 f"incidents) with the {policy} patrol path of {date}, its intercepted and missed "
                 "incidents.", partial(kde_patrol_map, edges[edges["scenario"] == scen], shift,
                                      incidents[incidents["scenario"] == scen], title=title))  # fmt: skip
    return figs


def reference_rows(episodes: pd.DataFrame, *, vary: str) -> pd.DataFrame:
    """The rows that differ only in ``vary``: the others held at their reference.

    Reference: evaluated on the city it was trained on, no noise (the lowest level),
    the forecaster most rows saw; ``vary="trained_on"`` keeps the transferred rows.
    """
    keep = pd.Series(True, index=episodes.index)
    if vary != "trained_on":
        keep &= episodes["trained_on"] == episodes["scenario"]
    if vary != "noise":
        keep &= episodes["noise"] == episodes["noise"].min()
    if vary != "forecaster":
        keep &= episodes["forecaster"] == episodes["forecaster"].mode().iloc[0]
    return episodes[keep]


def transfer_means(moved: pd.DataFrame) -> pd.DataFrame | None:
    """Reward per (algorithm on evaluation city, trained where): ``native`` or ``from <city>``,
    one bar per training city (with three cities, pooling them would hide which travels)."""
    transferred = set(moved.loc[moved["trained_on"] != moved["scenario"], "algo"])
    if not transferred:
        return None
    ev = moved[moved["algo"].isin(transferred)].copy()
    ev["trained"] = np.where(ev["trained_on"] == ev["scenario"], "native",
                             "from " + ev["trained_on"].astype(str))  # fmt: skip
    ev["evaluated"] = ev["algo"].astype(str) + " on " + ev["scenario"].astype(str)
    return policy_means(ev, ["evaluated", "trained"], "reward")


def _episode_figures(
    episodes: pd.DataFrame, draw: Callable[[str, str, Callable[[Path], Path]], None]
) -> None:
    """The held-out reward per policy; noise curves, transfer bars and forecast bars: each
    where episodes.csv varies that key."""
    native = reference_rows(episodes, vary="")
    if native["algo"].nunique() > 1:
        stats = policy_means(native, ["algo", "scenario"], "reward")
        best_first = list(stats.groupby("algo")["mean"].mean().sort_values(ascending=False).index)
        draw("reward.png", "Held-out reward per policy on each city's saved shifts (best "
             "first), mean and 95 % CI (over seeds for learners, over shifts for heuristics).",
             partial(grouped_bars, stats, group="algo", bar="scenario", groups=best_first,
                     ylabel=METRIC_WORDS["reward"], title="Held-out reward"))  # fmt: skip
    noisy = reference_rows(episodes, vary="noise")
    if noisy["noise"].nunique() > 1:
        draw("noise.png", "Reward and risk covered against telemetry noise level, mean and "
             "95 % CI (over seeds for learners, over shifts for heuristics).",
             lambda p: noise_curves(noisy, p))  # fmt: skip
    stats = transfer_means(reference_rows(episodes, vary="trained_on"))
    if stats is not None:
        draw("transfer.png", "Cross-city transfer: reward on the evaluation city of agents "
             "trained there (native) and on each other city (from …, no retraining); "
             "95 % CI over seeds.", partial(
                 grouped_bars, stats, group="evaluated", bar="trained", order=["native"],
                 ylabel=METRIC_WORDS["reward"], title="Native vs transferred agents"))  # fmt: skip
    forecast = reference_rows(episodes, vary="forecaster")
    if (forecast["forecaster"] != "scenario").any():  # the sweep's own rows are not a source
        forecast = forecast[forecast["forecaster"] != "scenario"]
    if forecast["forecaster"].nunique() > 1:
        scored = "scored_risk_covered" in forecast and (forecast["forecaster"] == "oracle").any()
        for name, metric in (
            ("intercepted", "intercepted"),
            ("risk_covered", "scored_risk_covered" if scored else "risk_covered"),
        ):
            words = (FORECAST_WORDS if scored else METRIC_WORDS)[metric]
            stats = policy_means(forecast, ["algo", "forecaster"], metric)
            draw(f"forecast_{name}.png", f"Forecast to patrol: {words} per policy, steered by "
                 "each source's risk on the same held-out shifts; mean and 95 % CI (over seeds "
                 "for learners, over shifts for heuristics).",
                 partial(grouped_bars, stats, group="algo", bar="forecaster", ylabel=words,
                         title=f"{words.capitalize()} by risk source", order=SOURCE_ORDER))  # fmt: skip
