"""The hypothesis profile of the run (tests/conftest.py): derandomized under CI, and kept by
the per-test settings that change only the number of examples."""

from __future__ import annotations

import os

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

EXPECTED = os.environ.get("HYPOTHESIS_PROFILE") or ("ci" if os.environ.get("CI") else "dev")


def test_the_loaded_profile_follows_the_environment():
    assert settings().derandomize is (EXPECTED == "ci")
    assert settings().deadline is None


def _draws() -> list:
    drawn = []

    @settings(max_examples=20)
    @given(st.floats(-1e3, 1e3), st.integers(0, 100))
    def prop(x, k):
        drawn.append((x, k))

    prop()
    return drawn


@pytest.mark.skipif(EXPECTED != "ci", reason="draws differ from run to run outside CI")
def test_ci_draws_the_same_examples_on_every_run():
    first, second = _draws(), _draws()
    assert first == second
    assert len(set(first)) > 5
