"""The study's report: every experiment folder under ``RUNS_DIR/experiments/`` on one page.

``RUNS_DIR/report/index.html`` and ``report.md``: the study's claims beside what
was measured, then per experiment its tables, figures and interactive maps, each
with the provenance that reproduces it (config, budget, seeds, dates, versions,
command). The experiments' files are copied under ``report/<experiment>/`` and
linked relatively, so the folder opens offline; no script but the maps' inlined
plotly.js, no CDN.
"""

from __future__ import annotations

import dataclasses
import html
import json
import re
import shutil
from pathlib import Path
from typing import Any

from experiments import study_files as sf
from experiments.report import STYLE

REPORT_STYLE = (
    STYLE
    + """
body{max-width:1180px;margin:2rem auto;padding:0 1rem;line-height:1.4}
table{max-width:100%}
th,td{overflow-wrap:break-word}
figure{display:block;margin:1rem 0}
figure img{width:auto;max-width:100%;height:auto}
iframe{width:100%;height:760px;border:1px solid #ddd}
table.claims th,table.claims td{text-align:left}
.agrees{background:#e5f5e0}.disagrees{background:#fde0dd}.not-comparable{background:#f0f0f0}
dl.prov{display:grid;grid-template-columns:max-content 1fr;gap:.1rem 1rem;font-size:.85rem}
dl.prov dt{font-weight:600}dl.prov dd{margin:0;overflow-wrap:anywhere}
code{background:#f6f6f6;padding:0 .2rem;overflow-wrap:anywhere}
"""
)


@dataclasses.dataclass
class Experiment:
    """One experiment folder as the report shows it (paths relative to the report folder)."""

    summary: sf.Summary
    run: dict[str, Any]
    tables: list[tuple[str, str]]  # (relative .md path, its markdown)
    figures: list[sf.Figure]
    maps: list[sf.Figure]
    missing: list[str]  # what summary.json names that the folder lacks


def _run_info(folder: Path) -> dict[str, Any]:
    path = folder / "run.json"
    return json.loads(path.read_text()) if path.is_file() else {}


def _gather(folder: Path, out: Path) -> Experiment:
    """Redraw the folder's figures and maps, copy them and its tables under ``out``."""
    from experiments.study_figures import figures_for
    from experiments.study_maps import maps_for

    summary = sf.read_summary(folder)
    figures = _merge(figures_for(folder), summary.figures)
    maps = _merge(maps_for(folder), summary.maps)
    missing = []
    for item in [f.path for f in figures + maps] + summary.tables:
        src = folder / item
        if not src.is_file():
            missing.append(item)
            continue
        dst = out / item
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, dst)
    present = [f for f in figures if f.path not in missing]
    rel = out.name
    return Experiment(
        summary=summary,
        run=_run_info(folder),
        tables=[
            (f"{rel}/{t}", _embedded((folder / t).read_text(), summary.title))
            for t in summary.tables
            if t not in missing
        ],  # fmt: skip
        figures=[sf.Figure(f"{rel}/{f.path}", f.caption) for f in present],
        maps=[sf.Figure(f"{rel}/{m.path}", m.caption) for m in maps if m.path not in missing],
        missing=missing,
    )


def _embedded(table: str, title: str) -> str:
    """A table.md under its experiment's heading: without its ``# <title>`` line (the page
    heads the experiment with it), its own headings one level down."""
    first, _, rest = table.partition("\n")
    body = rest.lstrip("\n") if first.strip() == f"# {title}" else table
    return re.sub(r"^(#+) ", r"#\1 ", body, flags=re.MULTILINE)


def _merge(drawn: list[sf.Figure], listed: list[sf.Figure]) -> list[sf.Figure]:
    """What the CSVs drew, then what summary.json lists beside it (once per path)."""
    seen = {f.path for f in drawn}
    return drawn + [f for f in listed if f.path not in seen]


def _provenance(exp: Experiment) -> list[tuple[str, str]]:
    s, run = exp.summary, exp.run
    versions = run.get("versions", {})
    dates = "; ".join(f"{k}: {v}" for k, v in s.dates.items())
    return [
        ("command", s.command),
        ("budget", s.budget),
        ("seeds", ", ".join(map(str, s.seeds))),
        ("scenarios", ", ".join(s.scenarios)),
        ("dates", dates),
        ("traffic", ", ".join(f"{k}: {v}" for k, v in s.traffic.items())),
        ("config", f"{s.experiment}/config.yaml, run.json"),
        ("git", str(run.get("git_sha", "unknown (no run.json)"))),
        ("versions", ", ".join(f"{k} {v}" for k, v in sorted(versions.items())) or "unknown"),
        ("created", str(run.get("created", "unknown"))),
        ("wall time", f"{s.wall_s / 60:.1f} min"),
    ]


def _made_by(exp: Experiment) -> str:
    """The line under each figure: how it was made and how to make it again."""
    s, run = exp.summary, exp.run
    git = str(run.get("git_sha", "?"))[:10]
    return (f"budget {s.budget}, seeds {', '.join(map(str, s.seeds))}, git {git}; "
            f"reproduce: {s.command} && patrol experiments report")  # fmt: skip


FIDELITY_COLUMNS = ("city", "mode", "used by", "edges compared", "edge travel time, median error",
                    "p90", "path travel time, median error", "heuristics ranked as in micro",
                    "measured")  # fmt: skip


def _fidelity(exps: list[Experiment], runs_dir: Path) -> tuple[list[list[str]], str]:
    """Each (city, mode) the experiments trained or evaluated in other than ``micro``, with the
    fidelity the cities bench measured for it (``RUNS_DIR/bench/cities.json``), and a note."""
    used: dict[tuple[str, str], set[str]] = {}
    for e in exps:
        for city, modes in e.summary.traffic.items():
            for mode in re.findall(r"(?:train|evaluate) (\w+)", modes):
                if mode != "micro":
                    used.setdefault((city, mode), set()).add(e.summary.experiment)
    path = runs_dir / "bench" / "cities.json"
    bench = json.loads(path.read_text()) if path.is_file() else {}
    metrics = bench.get("metrics", {})
    when = f"{bench.get('created', '')} git {str(bench.get('git_sha', '?'))[:10]}".strip()
    rows = []
    for (city, mode), names in sorted(used.items()):
        fid = {k.rpartition(".")[2]: v.get("value") for k, v in metrics.items()
               if k.startswith(f"fidelity.{city}.{mode}.")}  # fmt: skip
        shown = [_share(fid.get(k)) for k in ("edge_tt_rel_err_median", "edge_tt_rel_err_p90",
                                             "path_tt_rel_err_median")]  # fmt: skip
        same = (
            metrics.get(f"ranking_identical.{city}", {}).get("value") if mode == "replay" else None
        )
        edges = fid.get("edges")
        rows.append([city, mode, ", ".join(sorted(names)),
                     "not measured" if edges is None else f"{edges:.0f}", *shown,
                     "not measured" if same is None else ("yes" if same else "no"),
                     when if metrics else "—"])  # fmt: skip
    note = (f"From {path} (`make bench`: the cities bench drives the same paths in micro and "
            "in each faster mode, on windows of the DAY shift, whichever shift the experiments "
            "ran; docs/benchmarks.md).") if metrics else (
            f"No cities bench in {path.parent}: `make bench RUNS_DIR={runs_dir}` measures what "
            "each faster mode gives up against micro (docs/benchmarks.md has the last figures).")  # fmt: skip
    return rows, note


def _share(v: float | None) -> str:
    return "not measured" if v is None else f"{v:.1%}"


def _claim_rows(exps: list[Experiment]) -> list[tuple[str, sf.Claim]]:
    return [(e.summary.experiment, c) for e in exps for c in e.summary.claims]


def _html(exps: list[Experiment], skipped: list[str], runs_dir: Path) -> str:
    import markdown

    def esc(v: Any) -> str:
        return html.escape(str(v))

    claims = "".join(
        f"<tr class='{c.verdict.replace(' ', '-')}'><td>{esc(name)}</td><td>{esc(c.claim)}</td>"
        f"<td>{esc(c.study)}</td><td>{esc(c.measured)}</td><td>{esc(c.verdict)}</td></tr>"
        for name, c in _claim_rows(exps)
    )
    parts = [
        "<h2 id='claims'>The study's claims beside what was measured</h2>",
        "<table class='claims'><thead><tr><th>experiment</th><th>claim</th><th>the study</th>"
        f"<th>measured here</th><th>verdict</th></tr></thead><tbody>{claims}</tbody></table>"
        if claims
        else "<p>No experiment states a claim yet.</p>",
    ]
    rows, note = _fidelity(exps, runs_dir)
    if rows:
        head = "".join(f"<th>{esc(c)}</th>" for c in FIDELITY_COLUMNS)
        body = "".join("<tr>" + "".join(f"<td>{esc(v)}</td>" for v in r) + "</tr>" for r in rows)
        parts += ["<h2 id='fidelity'>What the faster traffic modes give up against micro</h2>",
                  f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>",
                  f"<p class='note'>{esc(note)}</p>"]  # fmt: skip
    for e in exps:
        s = e.summary
        prov = "".join(f"<dt>{esc(k)}</dt><dd>{esc(v)}</dd>" for k, v in _provenance(e))
        parts.append(f"<h2 id='{esc(s.experiment)}'>{esc(s.title)}</h2>")
        parts.append(f"<dl class='prov'>{prov}</dl>")
        parts += [f"<p class='note'>{esc(n)}</p>" for n in s.notes]
        parts += [markdown.markdown(text, extensions=["tables"]) for _, text in e.tables]
        made = esc(_made_by(e))
        for f in e.figures:
            parts.append(
                f"<figure><img src='{esc(f.path)}' alt='{esc(f.caption)}'>"
                f"<figcaption>{esc(f.caption)} <br><small>{made}</small></figcaption></figure>"
            )
        for m in e.maps:
            parts.append(
                f"<figure><iframe src='{esc(m.path)}' title='{esc(m.caption)}'></iframe>"
                f"<figcaption>{esc(m.caption)} <a href='{esc(m.path)}'>open alone</a>"
                "</figcaption></figure>"
            )
        if e.missing:
            parts.append(f"<p class='note'>summary.json names files the folder lacks: "
                         f"{esc(', '.join(e.missing))}.</p>")  # fmt: skip
    if skipped:
        parts.append(f"<p class='note'>Not shown (no summary.json): {esc(', '.join(skipped))}.</p>")
    toc = "".join(
        f"<li><a href='#{esc(e.summary.experiment)}'>{esc(e.summary.title)}</a></li>" for e in exps
    )
    return (
        "<!doctype html><html lang='en'><head><meta charset='utf-8'>"
        "<meta name='viewport' content='width=device-width,initial-scale=1'>"
        f"<title>Patrol testbed: the study's experiments</title><style>{REPORT_STYLE}</style>"
        "</head><body><h1>Patrol testbed: the study's experiments</h1>"
        f"<ul><li><a href='#claims'>claims</a></li>{toc}</ul>{''.join(parts)}</body></html>\n"
    )


def _markdown(exps: list[Experiment], skipped: list[str], runs_dir: Path) -> str:
    def cell(v: Any) -> str:
        return str(v).replace("|", "\\|").replace("\n", " ")

    lines = ["# Patrol testbed: the study's experiments", "",
             "## The study's claims beside what was measured", "",
             "| experiment | claim | the study | measured here | verdict |",
             "|---|---|---|---|---|"]  # fmt: skip
    lines += [
        f"| {cell(n)} | {cell(c.claim)} | {cell(c.study)} | {cell(c.measured)} | {c.verdict} |"
        for n, c in _claim_rows(exps)
    ]
    rows, note = _fidelity(exps, runs_dir)
    if rows:
        lines += ["", "## What the faster traffic modes give up against micro", "",
                  "| " + " | ".join(FIDELITY_COLUMNS) + " |",
                  "|" + "---|" * len(FIDELITY_COLUMNS)]  # fmt: skip
        lines += ["| " + " | ".join(cell(v) for v in r) + " |" for r in rows] + ["", note]
    for e in exps:
        lines += ["", f"## {e.summary.title}", ""]
        lines += [f"- {k}: `{v}`" if k == "command" else f"- {k}: {v}" for k, v in _provenance(e)]
        lines += [""] + [f"{n}" for n in e.summary.notes]
        for _, text in e.tables:
            lines += ["", text.strip()]
        for f in e.figures:
            lines += ["", f"![{f.caption}]({f.path})", "", f"*{f.caption}* ({_made_by(e)})"]
        for m in e.maps:
            lines += ["", f"[Interactive map: {m.caption}]({m.path})"]
    if skipped:
        lines += ["", f"Not shown (no summary.json): {', '.join(skipped)}."]
    return "\n".join(lines) + "\n"


def build_report(runs_dir: str | Path) -> tuple[Path, Path]:
    """Gather every experiment under ``runs_dir/experiments/`` into ``runs_dir/report/``.

    Returns (index.html, report.md). A folder without summary.json is named on the
    page, not shown; no experiment at all is an error that says what to run.
    """
    root = Path(runs_dir) / sf.EXPERIMENTS_SUBDIR
    folders = sorted(p for p in root.iterdir() if p.is_dir()) if root.is_dir() else []
    done = [p for p in folders if (p / sf.SUMMARY_FILE).is_file()]
    if not done:
        msg = (f"{root}: no experiment folder with a {sf.SUMMARY_FILE}; run "
               "`patrol experiments run NAME` first")  # fmt: skip
        raise FileNotFoundError(msg)
    out = Path(runs_dir) / sf.REPORT_SUBDIR
    out.mkdir(parents=True, exist_ok=True)
    exps = []
    for folder in done:
        target = out / folder.name
        shutil.rmtree(target, ignore_errors=True)  # no figure of an older run stays behind
        exps.append(_gather(folder, target))
    skipped = [p.name for p in folders if p not in done]
    index = out / "index.html"
    index.write_text(_html(exps, skipped, Path(runs_dir)))
    md = out / "report.md"
    md.write_text(_markdown(exps, skipped, Path(runs_dir)))
    return index, md
