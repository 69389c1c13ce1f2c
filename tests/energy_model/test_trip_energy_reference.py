"""Velocity queue of the GNSS-only pipeline chosen against an independent speed channel.

Simulated 1 Hz drives (speed and heading varying, white + random-walk position error, an
independent white speed error on the channel): the queue chosen by ``q_reference`` is scored by
the true RMSE of the pipeline's own speed at that queue against the exact speed of the
simulated motion, computed for every fixed queue with the same pipeline. Without
``q_reference`` the pipeline is the noise-only choice it was.
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from energy_model.gnss import enu_to_geodetic, geodetic_to_enu
from energy_model.kinematics import Q_RULES, gnss_kinematics
from energy_model.noise import auto_queue_size
from energy_model.trace import Trace
from energy_model.trip_energy import estimate_trip_energy
from energy_model.vehicle import Vehicle

ORIGIN = (43.87, 125.28, 0.0)
QS = range(1, 21)
CAR = Vehicle(
    Km=5.4e-4,
    Kv=0.40,
    Kt={"road": 210.0},
    mass_kg=1919.0,
    drivetrain_efficiency=0.95,
    regen_efficiency=0.9,
    auxiliary_power_w=590.0,
)
# Samples left out of the true RMSE at the ends (head of the longest queue, held end value).
HEAD, TAIL = 25, 5


def _drive(n, seed, *, sigma_white, rw_step, speed_sigma=0.2, lag_s=0.0):
    """A 1 Hz drive: (trace with a noisy ``speed_mps`` channel, true speed at the trace times).

    Positions are those of the true motion ``lag_s`` before each time stamp, plus white and
    random-walk noise per axis [m]; the channel is the true speed at the time stamp plus white
    noise [m/s], folded at zero as a speed over ground is.
    """
    rng = np.random.default_rng(seed)
    p = rng.uniform(0.0, 2.0 * np.pi, 3)

    def speed(x):
        return (
            9.0
            + 4.0 * np.sin(2 * np.pi * x / 70.0 + p[0])
            + 2.0 * np.sin(2 * np.pi * x / 19.0 + p[1])
        )

    def heading(x):
        return 0.8 * np.sin(2 * np.pi * x / 150.0 + p[2])

    t = np.arange(n, dtype=float) + 100.0
    sub = 20
    tf = np.linspace(t[0] - lag_s, t[-1] - lag_s, sub * (n - 1) + 1)
    vf, hf = speed(tf), heading(tf)
    h = tf[1] - tf[0]
    cols = []
    for comp in (vf * np.cos(hf), vf * np.sin(hf)):
        cum = np.concatenate([[0.0], np.cumsum(0.5 * (comp[1:] + comp[:-1]) * h)])
        cols.append(cum[::sub])
    truth = np.column_stack(cols)
    err = rng.normal(0.0, sigma_white, truth.shape)
    err += np.cumsum(rng.normal(0.0, rw_step, truth.shape), axis=0)
    pos = truth + err
    lat, lon, _ = enu_to_geodetic(pos[:, 0], pos[:, 1], origin=ORIGIN)
    channel = np.abs(speed(t) + rng.normal(0.0, speed_sigma, n))
    trace = Trace(t, lat, lon, channels={"speed_mps": channel}, name=f"drive{seed}")
    return trace, speed(t)


def _true_rmse(trace, v_true, **kwargs):
    """True speed RMSE of the pipeline at every fixed queue of ``QS`` [m/s]."""
    out = {}
    for Q in QS:
        kin = gnss_kinematics(trace, Q=Q, acceleration_Q=2, **kwargs)
        err = kin.speed_mps[HEAD:-TAIL] - v_true[HEAD:-TAIL]
        out[Q] = float(np.sqrt(np.mean(err**2)))
    return out


CASES = [(0.3, 0.02), (1.0, 0.1), (2.0, 0.0)]


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("sigma_white, rw_step", CASES)
def test_reference_queue_true_rmse_near_best(seed, sigma_white, rw_step):
    trace, v = _drive(1200, seed, sigma_white=sigma_white, rw_step=rw_step)
    rmse = _true_rmse(trace, v)
    best = min(rmse, key=rmse.get)
    kin = gnss_kinematics(trace, acceleration_Q=2, q_reference="speed_mps")
    assert kin.q_rule == "reference"
    assert 1 < best < max(QS)  # the best queue is interior: the test can tell
    assert rmse[kin.Q] <= 1.05 * rmse[best], (kin.Q, best)
    assert abs(kin.Q - best) <= 1


@pytest.mark.parametrize("seed", [3, 4])
def test_reference_beats_noise_only_choice_on_white_noise(seed):
    """2 m white noise (no timing glitches, filter off): the noise-only target (1 (m/s)^2)
    asks for a long queue whose lag costs more than 30 % in true RMSE; the reference choice
    stays within 5 % of the best."""
    trace, v = _drive(1200, seed, sigma_white=2.0, rw_step=0.0)
    rmse = _true_rmse(trace, v, repair_glitches=False)
    best = min(rmse.values())
    noise = gnss_kinematics(trace, acceleration_Q=2, repair_glitches=False)
    ref = gnss_kinematics(trace, acceleration_Q=2, repair_glitches=False, q_reference="speed_mps")
    assert noise.q_rule == "noise"
    assert rmse[min(noise.Q, max(QS))] > 1.3 * best
    assert rmse[ref.Q] <= 1.05 * best


@pytest.mark.parametrize("lag_s", [0.5, 1.0])
def test_lag_shift_places_channel_and_positions_alike(lag_s):
    """Positions lagging the time stamps by ``lag_s``, the channel not: with
    ``gnss_lag_s = lag_s`` the grid is off the time stamps by a fraction of a step (or a whole
    one) and the channel is read at the grid instants the positions are placed at; the choice
    is within one queue and 5 % of the best queue of the lag-corrected pipeline. (A channel
    misplaced by a constant time adds about ``lag^2 E[a^2]`` to every queue's criterion alike
    and hardly moves the choice, so this checks the lag path, not the placement itself.)"""
    trace, v = _drive(1200, 5, sigma_white=1.0, rw_step=0.05, lag_s=lag_s)
    rmse = _true_rmse(trace, v, gnss_lag_s=lag_s)
    best = min(rmse, key=rmse.get)
    kin = gnss_kinematics(trace, acceleration_Q=2, gnss_lag_s=lag_s, q_reference="speed_mps")
    assert abs(kin.Q - best) <= 1
    assert rmse[kin.Q] <= 1.05 * rmse[best]


def test_default_is_the_noise_only_choice_unchanged():
    """Without q_reference: Q is auto_queue_size on the chord distance (the pipeline's grid
    for a regular trace without held rows, glitch filter off), a speed channel changes
    nothing, and the series equal those of that Q given explicitly."""
    trace, _ = _drive(600, 7, sigma_white=1.0, rw_step=0.1)
    bare = Trace(trace.time_s, trace.lat_deg, trace.lon_deg)
    kin = gnss_kinematics(trace, repair_glitches=False)
    kin_bare = gnss_kinematics(bare, repair_glitches=False)
    east, north, _ = geodetic_to_enu(trace.lat_deg, trace.lon_deg)
    s = np.r_[0.0, np.cumsum(np.hypot(np.diff(east), np.diff(north)))]
    q_expected, _ = auto_queue_size(s, 1.0, 1.0, max_window=12)
    assert kin.q_rule == "noise"
    assert kin.Q == q_expected
    fixed = gnss_kinematics(trace, repair_glitches=False, Q=q_expected)
    assert fixed.q_rule == "given"
    for a in (kin_bare, fixed):
        assert_array_equal(kin.speed_mps, a.speed_mps)
        assert_array_equal(kin.acceleration_mps2, a.acceleration_mps2)
        assert_array_equal(kin.distance_m, a.distance_m)
    e = estimate_trip_energy(trace, CAR)
    e_bare = estimate_trip_energy(bare, CAR)
    assert e.energy_wh == e_bare.energy_wh
    assert_array_equal(e.power_w, e_bare.power_w)
    assert e.q_rule == "noise" and e.Q == e_bare.Q


def test_estimate_trip_energy_passes_the_reference():
    trace, _ = _drive(600, 8, sigma_white=2.0, rw_step=0.0)
    kin = gnss_kinematics(trace, q_reference="speed_mps")
    for method in ("proposed", "unbiased"):
        est = estimate_trip_energy(trace, CAR, method=method, q_reference="speed_mps")
        assert est.q_rule == "reference"
        assert est.Q == kin.Q
        fixed = estimate_trip_energy(trace, CAR, method=method, Q=kin.Q)
        assert fixed.q_rule == "given"
        assert est.energy_wh == fixed.energy_wh  # same queue, same everything else
    assert estimate_trip_energy(trace, CAR, method="two_point").q_rule == "given"
    assert estimate_trip_energy(trace, CAR, method="can_speed").q_rule == "none"
    assert set(Q_RULES) == {"given", "noise", "reference", "none"}


@pytest.mark.parametrize("n", [12, 15, 21])
def test_short_traces_clip_the_candidates(n):
    trace, _ = _drive(n, 9, sigma_white=0.5, rw_step=0.0)
    kin = gnss_kinematics(trace, q_reference="speed_mps")
    assert kin.q_rule == "reference"
    assert 1 <= kin.Q <= n - 2


def test_errors_name_the_argument_and_channel():
    trace, _ = _drive(200, 10, sigma_white=1.0, rw_step=0.0)
    with pytest.raises(ValueError, match=r"q_reference .*'doppler'.*available channels: speed_mps"):
        gnss_kinematics(trace, q_reference="doppler")
    bare = Trace(trace.time_s, trace.lat_deg, trace.lon_deg)
    with pytest.raises(ValueError, match=r"q_reference.*available channels: none"):
        estimate_trip_energy(bare, CAR, q_reference="speed_mps")
    for bad, what in ((np.nan, "NaN"), (-0.5, ">= 0")):
        v = trace.channels["speed_mps"].copy()
        v[17] = bad
        broken = Trace(trace.time_s, trace.lat_deg, trace.lon_deg, channels={"sog_mps": v})
        with pytest.raises(ValueError, match=rf"'sog_mps'.*{what}.*|'sog_mps'.*sample 17"):
            gnss_kinematics(broken, q_reference="sog_mps")
        with pytest.raises(ValueError, match="sample 17"):
            estimate_trip_energy(broken, CAR, q_reference="sog_mps")
    with pytest.raises(ValueError, match="either Q .* or q_reference"):
        gnss_kinematics(trace, Q=4, q_reference="speed_mps")
    for method in ("two_point", "can_speed"):
        with pytest.raises(ValueError, match=f"q_reference.*method '{method}'"):
            estimate_trip_energy(trace, CAR, method=method, q_reference="speed_mps")


def _hold(trace, rows):
    """The trace with the positions of ``rows`` held at the previous row's (no new fix)."""
    lat, lon = trace.lat_deg.copy(), trace.lon_deg.copy()
    for i in rows:
        lat[i], lon[i] = lat[i - 1], lon[i - 1]
    return Trace(trace.time_s, lat, lon, channels=trace.channels)


def test_dropouts_are_not_scored():
    """A 40 s dropout of rows and 30 s of held positions while moving: the distance there is an
    interpolation and is not scored; the choice stays within one queue and 5 % of the best of
    the same pipeline on the measured stretches. (Here 6 % of the epochs are left out, and
    scoring them too moves the choice by one queue at most: the test below checks the mask.)"""
    trace, v = _drive(1200, 11, sigma_white=1.0, rw_step=0.05)
    keep = np.r_[0:400, 440:1200]
    holey = _hold(
        Trace(
            trace.time_s[keep],
            trace.lat_deg[keep],
            trace.lon_deg[keep],
            channels={"speed_mps": trace.channels["speed_mps"][keep]},
        ),
        range(700, 730),
    )
    v = v[keep]
    rmse = {}
    moving = np.ones(keep.size, dtype=bool)
    moving[[0, *range(395, 430), *range(690, 745)]] = False  # dropout, held rows, their queues
    moving[:HEAD] = moving[-TAIL:] = False
    for Q in QS:
        kin = gnss_kinematics(holey, Q=Q, acceleration_Q=2)
        rmse[Q] = float(np.sqrt(np.mean((kin.speed_mps[moving] - v[moving]) ** 2)))
    best = min(rmse, key=rmse.get)
    kin = gnss_kinematics(holey, acceleration_Q=2, q_reference="speed_mps")
    assert kin.q_rule == "reference"
    assert abs(kin.Q - best) <= 1
    assert rmse[kin.Q] <= 1.05 * rmse[best]


def test_fixes_sparser_than_the_rows_cannot_be_scored():
    """Every other row a held position (fixes every 2 s in a 1 Hz log): no grid stretch has a
    fix at every instant; the error says so instead of scoring interpolations."""
    trace, _ = _drive(300, 12, sigma_white=0.5, rw_step=0.0)
    sparse = _hold(trace, range(1, 300, 2))
    with pytest.raises(ValueError, match=r"q_reference 'speed_mps': no stretch of .* sparser"):
        gnss_kinematics(sparse, q_reference="speed_mps")
    assert gnss_kinematics(sparse).q_rule == "noise"  # the noise-only choice still works
