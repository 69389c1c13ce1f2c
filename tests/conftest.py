"""Shared fixtures: where the third-party data lies (tests skip cleanly without it)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _shared_dir() -> Path:
    env = os.environ.get("EVPLAN_SHARED")
    return Path(env) if env else ROOT.parent / "shared"


SHARED = _shared_dir()
DATA = SHARED / "data"


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    return SHARED


@pytest.fixture(scope="session")
def motives_dir() -> Path:
    path = DATA / "motives"
    if not (path / "manifest.csv").exists():
        pytest.skip("MOTIVES data not available")
    return path


@pytest.fixture(scope="session")
def gsdc_dir() -> Path:
    path = DATA / "gsdc"
    if not path.is_dir():
        pytest.skip("GSDC data not available")
    return path


@pytest.fixture(scope="session")
def grid_script() -> Path:
    path = SHARED / "bench" / "grid_network.py"
    if not path.exists():
        pytest.skip("benchmark grid generator not available")
    return path
