"""The import rules of docs/architecture.md, kept by CI: which package may import which."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("patrol_io", "patrol_sim", "agents", "forecasting", "sumo_nets", "experiments")
# package -> the project packages it may import (docs/architecture.md, "Which may import which")
ALLOWED = {
    "patrol_io": set(),
    "patrol_sim": {"patrol_io"},
    "forecasting": {"patrol_io"},
    "sumo_nets": {"patrol_io"},
    "agents": {"patrol_sim", "patrol_io"},
    "experiments": set(PACKAGES) - {"experiments"},
}

_LOAD_ALL = """
import importlib, json, pkgutil, sys
pkg = importlib.import_module(sys.argv[1])
for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."):
    importlib.import_module(m.name)
print(json.dumps(sorted({name.split(".")[0] for name in sys.modules})))
"""


@pytest.mark.parametrize("package", PACKAGES)
def test_a_package_loads_only_what_it_may(package: str) -> None:
    """Import the package and every module in it in a fresh interpreter; list what got loaded."""
    res = subprocess.run(
        [sys.executable, "-c", _LOAD_ALL, package],
        capture_output=True, text=True, cwd=ROOT, timeout=300,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr[-3000:]
    loaded = set(json.loads(res.stdout.strip().splitlines()[-1])) & set(PACKAGES)
    forbidden = loaded - ALLOWED[package] - {package}
    assert not forbidden, f"importing {package} loads {sorted(forbidden)} (docs/architecture.md)"


def _imports(path: Path) -> set[str]:
    """Top-level names of every absolute import in a file, those inside functions too."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


@pytest.mark.parametrize("package", PACKAGES)
def test_no_import_statement_breaks_the_rules(package: str) -> None:
    """The same rule for lazy imports (inside functions), which loading the modules does not run."""
    bad = [
        f"{path.relative_to(ROOT)} imports {sorted(found)}"
        for path in sorted((ROOT / package).rglob("*.py"))
        if (found := (_imports(path) & set(PACKAGES)) - ALLOWED[package] - {package})
    ]
    assert not bad, "\n".join(bad)


# Files of the cities branch (issue 12) that still name scenario.yaml in a message or an
# existence check; they import patrol_io.scenario_file once that branch is merged.
PENDING = {"patrol_sim/env.py", "experiments/bench/env_bench.py"}


def test_contract_files_are_opened_by_the_contract_package_only() -> None:
    """scenario.yaml and the risk tables' file names are spelled in patrol_io alone."""
    names = ("scenario.yaml", "zone_risk.parquet", "edge_zone.parquet", "edge_risk.parquet")
    bad = []
    for package in PACKAGES:
        if package == "patrol_io":
            continue
        for path in sorted((ROOT / package).rglob("*.py")):
            if str(path.relative_to(ROOT)) in PENDING:
                continue
            tree = ast.parse(path.read_text(), str(path))
            doc_nodes = {
                id(n.body[0].value)
                for n in ast.walk(tree)
                if isinstance(n, ast.Module | ast.FunctionDef | ast.ClassDef | ast.AsyncFunctionDef)
                and n.body
                and isinstance(n.body[0], ast.Expr)
            }
            for node in ast.walk(tree):
                if isinstance(node, ast.Constant) and isinstance(node.value, str):
                    if id(node) in doc_nodes:
                        continue
                    hit = [n for n in names if n in node.value and node.value.strip() == n]
                    if hit:
                        bad.append(f"{path.relative_to(ROOT)}:{node.lineno} spells {hit[0]}")
    assert not bad, "\n".join(bad)
