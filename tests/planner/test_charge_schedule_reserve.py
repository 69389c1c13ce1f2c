"""``charge_schedule`` never crosses the reserve: every arrival of a feasible schedule is at
or above ``soc_min * C`` (up to round-off of 1e-9 Wh + 1e-12 C), on cases that used to end a
few 1e-8 Wh under it, and on seeded random walks checked by an exact replay."""

from __future__ import annotations

import numpy as np
import pytest

from planner.convex import charge_schedule

C_WH, SOC_MIN = 600.0, 0.1
ROUND_OFF_WH = 1e-9 + 1e-12 * C_WH


def _schedule(e, chargers, soc0, soc_max, objective):
    K = len(e)
    walk = [f"n{i}" for i in range(K + 1)]
    power = {f"n{i}": 10e3 + 5e3 * i for i in chargers if i < K}
    r = charge_schedule(
        walk,
        e,
        np.full(K, 10.0),
        power,
        objective=objective,
        capacity_wh=C_WH,
        soc_initial=soc0,
        soc_min=SOC_MIN,
        soc_max=soc_max,
    )
    return r, walk, power


def _replay_min(r, e, soc0, soc_max) -> float:
    """Least arrival SoC [Wh] of the schedule's charges, replayed independently."""
    s, cap, low = soc0 * C_WH, soc_max * C_WH, np.inf
    for i in range(len(e) + 1):
        low = min(low, s)
        s += r.charge_wh[i]
        if i < len(e):
            s = min(s - e[i], cap)
    return low


# cases that arrived 2e-8 to 1e-5 Wh under a 60 Wh reserve before the fix
PINNED = [
    ([40.93337961387152, 285.0926802104956], [0, 1, 5], 0.31173540553237533, 0.9440909822270861),
    ([39.58902298274825, 196.09158300266864], [0, 1], 0.3391372618629248, 0.6024707315137112),
    (
        [-56.63958497729524, 107.10680773348179, 269.18618290845666],
        [0, 2, 5],
        0.5127266762605134,
        0.7241361345714225,
    ),
]


@pytest.mark.parametrize("objective", ["time", "energy"])
@pytest.mark.parametrize("case", PINNED)
def test_pinned_cases_stay_on_or_above_the_reserve(case, objective):
    e, chargers, soc0, soc_max = case
    r, _, _ = _schedule(e, chargers, soc0, soc_max, objective)
    assert r.feasible
    assert r.soc_arrival_wh.min() >= SOC_MIN * C_WH - ROUND_OFF_WH
    assert _replay_min(r, e, soc0, soc_max) >= SOC_MIN * C_WH - ROUND_OFF_WH


@pytest.mark.parametrize("seed", range(4))
def test_random_walks_never_cross_the_reserve(seed):
    rng = np.random.default_rng(seed)
    feasible = 0
    for trial in range(150):
        K = int(rng.integers(1, 7))
        e = rng.uniform(-300, 400, K).tolist()
        chargers = sorted(set(rng.integers(0, 6, int(rng.integers(0, 4))).tolist()))
        soc0, soc_max = rng.uniform(0.1, 1.0), rng.uniform(0.6, 1.0)
        r, _, _ = _schedule(e, chargers, soc0, soc_max, ("time", "energy")[trial % 2])
        if r.feasible:
            feasible += 1
            assert r.soc_arrival_wh.min() >= SOC_MIN * C_WH - ROUND_OFF_WH, (e, chargers, soc0)
            np.testing.assert_allclose(
                _replay_min(r, e, soc0, soc_max), r.soc_arrival_wh.min(), atol=1e-6
            )
    assert feasible > 30  # the check ran on many feasible schedules
