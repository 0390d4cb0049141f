"""A report page a person opens: one self-contained HTML file beside the run's files.

No scripts, no CDN: a table of the metrics and the run's PNGs by relative path,
so the folder can be zipped, mailed and opened offline.
"""

from __future__ import annotations

import html
from collections.abc import Sequence
from pathlib import Path
from typing import Any

STYLE = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:2rem;color:#222}
table{border-collapse:collapse;margin:1rem 0;font-size:.9rem}
th,td{border:1px solid #ccc;padding:.3rem .6rem;text-align:right}
th:first-child,td:first-child{text-align:left}
th{background:#f3f3f3}
figure{display:inline-block;margin:.5rem;vertical-align:top}
figure img{max-width:560px;border:1px solid #ddd}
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
    notes: Sequence[str] = (),
) -> Path:
    """``figures``: (file name relative to out_dir, caption)."""
    head = "".join(f"<th>{html.escape(c)}</th>" for c in columns)
    body = "".join(
        "<tr>" + "".join(f"<td>{_fmt(r.get(c))}</td>" for c in columns) + "</tr>" for r in rows
    )
    figs = "".join(
        f'<figure><img src="{html.escape(src)}" alt="{html.escape(cap)}">'
        f"<figcaption>{html.escape(cap)}</figcaption></figure>"
        for src, cap in figures
    )
    extra = "".join(f"<li>{html.escape(n)}</li>" for n in notes)
    page = (
        f"<!doctype html><html lang='en'><head><meta charset='utf-8'>"
        f"<title>{html.escape(title)}</title><style>{STYLE}</style></head><body>"
        f"<h1>{html.escape(title)}</h1><p>{html.escape(intro)}</p>"
        f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"
        f"{figs}<ul>{extra}</ul></body></html>\n"
    )
    path = out_dir / "index.html"
    path.write_text(page)
    return path
