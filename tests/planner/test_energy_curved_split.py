"""Energy objective with curved chargers: the charging on the chosen walk is its least-time one.

The energy is checked against the least energy over the candidate walks of
``tests/planner/reference.py`` (flat corridors: no regeneration, so a walk's energy is the sum
of its edges' and does not depend on how the charge is split). The time is checked against an
independent optimum of the charging on the answer's own walk: the dynamic programme over a fine
SoC grid of ``tests/planner/test_curved_exact.py``, polished by SLSQP. A split chosen on a
coarse grid of the usable window (the label search's own tie-break) takes visibly longer on some
of these walks, so the test fails without the exact split.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

import planner
from planner.models import Battery

from .reference import TooManyWalks, candidate_walks, recompute_answer, walk_feasible
from .test_curved_exact import curved_line_case, walk_grid, walk_polish


def least_energy(q, net, bat):
    """Least energy [Wh] over the feasible candidate walks (inf if none)."""
    walks, _ = candidate_walks(net, q["origin"], q["destination"], k_max=4, max_walks=1500)
    best = math.inf
    for w in walks:
        w = list(w)
        if walk_feasible(w, net, bat):
            best = min(best, sum(net.edges[(a, b)][0] for a, b in itertools.pairwise(w)))
    return best


def walk_least_time(walk, net, bat):
    """Least drive plus charging time [s] on one fixed walk (grid DP, then SLSQP)."""
    t, y = walk_grid(walk, net, bat, n_levels=200)
    return walk_polish(walk, net, bat, y) if y else t


SEEDS = range(24)


def _case(seed):
    rng = np.random.default_rng(5000 + seed)
    while True:
        q, net = curved_line_case(rng)
        q["objective"] = "energy"
        bat = Battery(**q["battery"])
        try:
            return q, net, bat, least_energy(q, net, bat)
        except TooManyWalks:
            continue


@pytest.mark.parametrize("seed", SEEDS)
def test_energy_optimum_charges_its_walk_in_least_time(seed):
    q, net, bat, e_ref = _case(seed)
    ans = planner.plan(q)
    if e_ref == math.inf:
        assert not ans.feasible
        return
    assert ans.feasible, ans.reason
    d = ans.model_dump()
    rec = recompute_answer(d, net, bat, q["origin"], q["destination"])
    assert rec["min_soc"] >= bat.soc_min - 1e-9
    assert_allclose(d["energy_wh"], e_ref, rtol=1e-9)
    t_ref = walk_least_time(list(ans.path), net, bat)
    # never slower than the independent optimum on this walk, never faster beyond its grid
    # and polishing tolerance
    assert d["total_time_s"] <= t_ref * (1 + 1e-9) + 1e-6, (d["total_time_s"], t_ref)
    assert d["total_time_s"] >= t_ref * (1 - 1e-4)
    if ans.charging_stops:
        assert "exact" in ans.reason and "least-time" in ans.reason, ans.reason


def test_the_cases_split_charge_between_curved_stops():
    """The cases above are not trivial: several need two or more charging stops."""
    multi = 0
    for seed in SEEDS:
        q, _net, _bat, e_ref = _case(seed)
        if e_ref < math.inf:
            multi += len(planner.plan(q).charging_stops) >= 2
    assert multi >= 6
