"""Shared fixtures: where the third-party data lies (tests skip cleanly without it), and the
hypothesis profiles.

Hypothesis profiles: ``ci`` (chosen when ``CI`` is set, as ``.ci/run`` does) draws the same
examples on every run (``derandomize``), so a property that fails in CI fails again when run
again, and prints the reproduction blob; ``dev`` (the default elsewhere) draws new examples
each run and keeps failures in the local example database. Cases a property once found are
pinned in its test with ``@example``. ``HYPOTHESIS_PROFILE`` picks a profile explicitly.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import settings

settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True, database=None)
settings.register_profile("dev", derandomize=False, deadline=None, print_blob=True)
settings.load_profile(
    os.environ.get("HYPOTHESIS_PROFILE") or ("ci" if os.environ.get("CI") else "dev")
)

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
