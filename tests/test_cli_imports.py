"""`patrol --help`, a stage's help and a refused command import no heavy package.

Every `patrol` call pays its imports before it does anything; torch, the
SUMO bindings and the geospatial stack cost seconds. A verb imports them
when it runs, so the command line answers at once.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from experiments.cli import STAGES

HEAVY = (
    "torch", "torchrl", "libsumo", "traci", "geopandas", "matplotlib", "pandas", "shapely", "scipy",
)  # fmt: skip

# runs `patrol ARGV…` in a fresh interpreter, then names the heavy packages it loaded
RUNNER = """
import json, sys
from experiments.cli import main
heavy = json.loads(sys.argv[1])
try:
    code = main(sys.argv[2:])
except SystemExit as exc:
    code = exc.code
commands = sorted(m for m in sys.modules if m.startswith("experiments.commands."))
print(json.dumps({"code": code, "heavy": sorted(m for m in heavy if m in sys.modules),
                  "commands": commands}))
"""


def _cli(*argv: str) -> dict:
    out = subprocess.run(
        [sys.executable, "-c", RUNNER, json.dumps(HEAVY), *argv],
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_top_level_help_imports_no_command_module() -> None:
    res = _cli("--help")
    assert res == {"code": 0, "heavy": [], "commands": []}


@pytest.mark.parametrize("stage", sorted(STAGES))
def test_stage_help_imports_nothing_heavy(stage: str) -> None:
    res = _cli(stage, "--help")
    assert (res["code"], res["heavy"]) == (0, [])
    assert set(STAGES[stage][1]) <= set(res["commands"])  # the stage's verbs, registered


@pytest.mark.parametrize(
    "argv",
    [
        ("agents", "train"),  # --algo missing
        ("nets", "build-osm", "--osm", "x.osm"),  # --name missing
        ("forecast", "train", "--bogus"),
        ("agents", "train", "--algo", "ddqn", "--scenario", "nowhere"),  # not built
        ("city", "add", "--osm", "x.osm", "--name", "x"),  # no crime data, no --risk
    ],
)
def test_refused_command_imports_nothing_heavy(argv: tuple[str, ...]) -> None:
    res = _cli(*argv)
    assert (res["code"], res["heavy"]) == (2, [])
