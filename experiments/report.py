"""A report page a person opens: one self-contained HTML file beside the run's files (the demo's).

No scripts, no CDN: a table of the metrics and the run's PNGs by relative path,
so the folder can be zipped, mailed and opened offline.
"""

from __future__ import annotations

import html
from collections.abc import Sequence
from pathlib import Path
from typing import Any

# the page is read at a laptop's width: tables wrap their cells rather than overflow,
# figures fill a column of a grid (two side by side at 1 280 px), wide ones the row
STYLE = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;color:#222;
max-width:1180px;margin:2rem auto;padding:0 1rem}
table{border-collapse:collapse;margin:1rem 0;font-size:.9rem;max-width:100%}
th,td{border:1px solid #ccc;padding:.3rem .6rem;text-align:right;overflow-wrap:break-word}
th:first-child,td:first-child{text-align:left;white-space:nowrap}
td{font-variant-numeric:tabular-nums}
th{background:#f3f3f3}
.figs{display:grid;grid-template-columns:repeat(auto-fill,minmax(520px,1fr));gap:1rem}
figure{margin:0}
figure.wide{grid-column:1/-1}
figure img{width:100%;height:auto;border:1px solid #ddd}
figcaption{font-size:.85rem;color:#555}
"""


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:,.3g}" if abs(v) < 1000 else f"{v:,.0f}"
    return html.escape("" if v is None else str(v))


def write_report(
    out_dir: Path,
    *,
    title: str,
    intro: str,
    rows: Sequence[dict[str, Any]],
    columns: Sequence[str],
    figures: Sequence[tuple[str, str]],
    wide: Sequence[str] = (),
    notes: Sequence[str] = (),
) -> Path:
    """``figures``: (file name relative to out_dir, caption); those in ``wide`` span the row."""
    head = "".join(f"<th>{html.escape(c)}</th>" for c in columns)
    body = "".join(
        "<tr>" + "".join(f"<td>{_fmt(r.get(c))}</td>" for c in columns) + "</tr>" for r in rows
    )
    figs = "".join(
        f'<figure{" class=wide" if src in wide else ""}><img src="{html.escape(src)}" '
        f'alt="{html.escape(cap)}"><figcaption>{html.escape(cap)}</figcaption></figure>'
        for src, cap in figures
    )
    extra = "".join(f"<li>{html.escape(n)}</li>" for n in notes)
    page = (
        f"<!doctype html><html lang='en'><head><meta charset='utf-8'>"
        f"<title>{html.escape(title)}</title><style>{STYLE}</style></head><body>"
        f"<h1>{html.escape(title)}</h1><p>{html.escape(intro)}</p>"
        f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"
        f"<div class='figs'>{figs}</div><ul>{extra}</ul></body></html>\n"
    )
    path = out_dir / "index.html"
    path.write_text(page)
    return path
