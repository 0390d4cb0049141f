"""Open a page in headless Chromium (Debian's, driven by playwright) and say what broke.

The browser is the system's ``chromium``: where it is missing the ``chromium``
fixture installs it (apt-get, as root) and skips, saying why, only where it cannot.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import pytest

CHROMIUM_FLAGS = [
    "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]  # fmt: skip
PAGE_WIDTH_PX = 1280


def find_or_install_chromium() -> str:
    """The chromium binary; installs Debian's package where it is missing (root only)."""
    found = shutil.which("chromium")
    if found:
        return found
    if os.geteuid() != 0 or shutil.which("apt-get") is None:
        pytest.skip("chromium is not installed and this user cannot apt-get install it")
    for cmd in (["apt-get", "update", "-q"], ["apt-get", "install", "-y", "-q", "chromium"]):
        res = subprocess.run(cmd, capture_output=True, text=True, check=False, timeout=900)
        if res.returncode != 0:
            pytest.skip(f"chromium missing and `{' '.join(cmd)}` failed: {res.stderr[-300:]}")
    found = shutil.which("chromium")
    if not found:
        pytest.skip("apt-get installed chromium but no `chromium` is on PATH")
    return found


@dataclass
class PageCheck:
    """What a page did in the browser at 1 280 px."""

    images: dict[str, bool] = field(default_factory=dict)  # src → decoded with a size
    # iframe file → (plotly traces in the figure's data, traces drawn; -1: no plotly.js)
    maps: dict[str, tuple[int, int]] = field(default_factory=dict)
    errors: list[str] = field(default_factory=list)  # console errors, page errors, failed loads
    too_wide: list[str] = field(default_factory=list)  # tables wider than the page
    page_width: int = 0
    scroll_width: int = 0


def check_page(chromium: str, page: Path) -> PageCheck:
    from playwright.sync_api import sync_playwright

    out = PageCheck()
    with tempfile.TemporaryDirectory() as profile, sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(
            profile, executable_path=chromium, headless=True, args=CHROMIUM_FLAGS,
            viewport={"width": PAGE_WIDTH_PX, "height": 900},
        )  # fmt: skip
        tab = ctx.new_page()
        tab.on("console", lambda m: out.errors.append(m.text) if m.type == "error" else None)
        tab.on("pageerror", lambda e: out.errors.append(f"page error: {e}"))
        tab.on("requestfailed", lambda r: out.errors.append(f"failed to load {r.url}"))
        tab.goto(page.resolve().as_uri(), wait_until="load")
        for src, ok in tab.evaluate(
            "[...document.images].map(i => [i.getAttribute('src'), i.complete && i.naturalWidth > 0])"
        ):
            out.images[src] = ok
        for frame in tab.frames[1:]:
            traces = frame.evaluate(
                "typeof Plotly === 'undefined' ? [-1, -1] : "
                "[document.querySelector('.js-plotly-plot').data.length, "
                "document.querySelectorAll('.scatterlayer .trace').length]"
            )
            out.maps[frame.url.rsplit("/", 1)[-1]] = tuple(traces)
        out.page_width = tab.evaluate("document.documentElement.clientWidth")
        out.scroll_width = tab.evaluate("document.documentElement.scrollWidth")
        out.too_wide = tab.evaluate(
            f"[...document.querySelectorAll('table')].filter(t => t.getBoundingClientRect().right > {out.page_width})"
            ".map(t => t.innerText.slice(0, 80))"
        )
        ctx.close()
    return out
