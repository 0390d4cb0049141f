"""Shared fixtures: the real data folder, the built synthetic city, the hand-made crossroads."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from testkit import crossroads_scenario

from experiments.paths import data_dir
from patrol_sim.env import PatrolEnv


@pytest.fixture(scope="session")
def data() -> Path:
    """The real data folder (../shared/data or $PATROL_DATA_DIR); skips the test without it."""
    path = data_dir()
    if path is None:
        pytest.skip("shared data not available (set PATROL_DATA_DIR)")
    return path


@pytest.fixture(scope="session")
def synthetic_build(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The synthetic city built once per session (planted risk tables)."""
    from sumo_nets.recipes import build_scenario

    root = tmp_path_factory.mktemp("build")
    return build_scenario("synthetic", build=root, seed=0).parent


@pytest.fixture
def synthetic_copy(synthetic_build: Path, tmp_path: Path) -> Path:
    """A private copy of the built synthetic city, safe to edit by hand in a test."""
    dst = tmp_path / "synthetic"
    shutil.copytree(synthetic_build, dst)
    return dst


@pytest.fixture
def crossroads_env(tmp_path: Path):
    """Factory: a PatrolEnv on a fresh crossroads scenario (no traffic, no incidents)."""
    envs: list[PatrolEnv] = []

    def make(scenario: dict | None = None, **settings) -> PatrolEnv:
        for env in envs:
            env.close()  # libsumo: one simulation per process
        folder = crossroads_scenario(tmp_path / f"x{len(envs)}", **(scenario or {}))
        env = PatrolEnv(folder, **{"background_traffic": False, "incidents": "none", **settings})
        envs.append(env)
        return env

    yield make
    for env in envs:
        env.close()
