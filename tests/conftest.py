"""Shared fixtures: a built synthetic city (real netconvert/randomTrips), data paths."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from experiments.paths import data_dir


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
