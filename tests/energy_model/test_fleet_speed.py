"""The fast noise estimate of the fleet path against a slow, independent reference.

:func:`energy_model.noise.estimate_position_noise` computes every window's fit residuals once
on the whole trace and takes the blocks of its significance test as slices of them. The
reference here refits every window of every block and of the whole trace from scratch, by
least squares on a Vandermonde design (``numpy.linalg.lstsq``, an SVD, not the closed forms
or projectors of the module), and applies the estimator's rules as its docstring states them.
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.optimize import nnls

from energy_model.fleet import split_trips
from energy_model.kinematics import along_track, gnss_kinematics, project_trace
from energy_model.noise import auto_queue_size, estimate_position_noise
from energy_model.studies.fleet_simulation import synthetic_vehicle_day

SMALL_DAY = {"day_s": 2400.0, "trip_s": (300, 600), "gap_s": (120, 240)}


def _design(w: int, degree: int) -> np.ndarray:
    u = np.arange(w, dtype=float) - (w - 1) / 2.0
    return np.vander(u, degree + 1, increasing=True)


def _mean_rss(x: np.ndarray, w: int, degree: int) -> float:
    """Mean over windows and columns of the residual sum of squares of each window's fit."""
    V = _design(w, degree)
    n = x.shape[0]
    # every window of every column as one right-hand side
    B = np.stack([x[i : i + w, c] for i in range(n - w + 1) for c in range(x.shape[1])], axis=1)
    B = B - B[:1]  # each window from its first sample: the fit's residuals are the same
    coef = np.linalg.lstsq(V, B, rcond=None)[0]
    return float(np.mean(np.sum((B - V @ coef) ** 2, axis=0)))


def _rw_trace(w: int, degree: int) -> float:
    """E[RSS] of the fit to a unit random walk: tr((I - H) C), C = min(i, j)."""
    V = _design(w, degree)
    H = V @ np.linalg.lstsq(V, np.eye(w), rcond=None)[0]
    i = np.arange(1, w + 1, dtype=float)
    return float(np.trace((np.eye(w) - H) @ np.minimum.outer(i, i)))


def _fit(x, ws, design):
    rss = np.array([_mean_rss(x, w, design.degree) for w in ws])
    scale = 1.0 / design.a[:, 0]
    coef, _ = nnls(design.a * scale[:, None], rss * scale)
    return coef


class _Design:
    def __init__(self, ws, degree, white_only=False):
        cols = [ws - degree - 1.0] + ([] if white_only else [[_rw_trace(w, degree) for w in ws]])
        self.a = np.column_stack(cols)
        self.degree = degree


def reference_noise(x, dt, max_window=12, degree=1):
    """``(sigma_white, random_walk_rate, random_walk_se)`` refitted window by window."""
    x = np.asarray(x, dtype=float)
    x = x[:, None] if x.ndim == 1 else x
    n = x.shape[0]
    wmax = min(max_window, n // 3)
    ws = np.arange(degree + 2, wmax + 1)
    design = _Design(ws, degree)
    var_white, step = _fit(x, ws, design)
    se = float("nan")
    n_blocks = min(8, n // (3 * wmax))
    if n_blocks >= 4:
        size = n // n_blocks
        blocks = [_fit(x[k * size : (k + 1) * size], ws, design)[1] for k in range(n_blocks)]
        se = float(np.std(blocks, ddof=1) / np.sqrt(n_blocks))
        if step < 3.0 * se:
            step = 0.0
            var_white = _fit(x, ws, _Design(ws, degree, white_only=True))[0]
    return np.sqrt(var_white), step / dt, se / dt


def _trips(seed, noise_m):
    day = synthetic_vehicle_day(seed, noise_m=noise_m, **SMALL_DAY)
    return split_trips(day)


@pytest.mark.parametrize("seed, noise_m", [(0, 1.5), (1, 0.3), (2, 4.0)])
def test_noise_estimate_matches_window_by_window_refit(seed, noise_m):
    trip = _trips(seed, noise_m)[0]
    along = along_track(trip)
    track = project_trace(trip)
    xy = np.column_stack([track.east_m, track.north_m])
    cases = [
        (along.distance_m, 1, 12),  # the along-track noise and the velocity queue's
        (along.distance_m, 3, 12),  # the acceleration queue's (cubic fits)
        (xy, 2, 12),  # the secant span's (planar fixes, quadratic fits)
        (along.distance_m[:150], 1, 12),  # too short for blocks: no standard error
    ]
    for x, degree, wmax in cases:
        got = estimate_position_noise(x, 1.0, max_window=wmax, degree=degree)
        white, rate, se = reference_noise(x, 1.0, wmax, degree)
        assert_allclose(got.sigma_white_m, white, rtol=1e-12)
        assert_allclose(got.random_walk_m2ps, rate, rtol=1e-12, atol=1e-300)
        assert_allclose(got.random_walk_se_m2ps, se, rtol=1e-12, equal_nan=True)


def test_the_velocity_queue_reuses_the_along_track_noise_estimate():
    """The queue of the kinematics is the one auto_queue_size picks when it estimates the
    noise itself; and a noise estimate of other windows is refused, naming ``noise``."""
    for trip in _trips(3, 1.5)[:3]:
        along = along_track(trip)
        s = along.distance_m
        m = s.size
        q_own, noise_own = auto_queue_size(s, along.time_step_s, max_window=min(12, m - 1))
        assert noise_own == along.noise
        assert gnss_kinematics(trip).Q == min(q_own, m - 1)
    other = estimate_position_noise(s, 1.0, max_window=8)
    with pytest.raises(ValueError, match="noise"):
        auto_queue_size(s, 1.0, max_window=12, noise=other)
