"""Queue size chosen against an independent speed measurement (``reference_queue_size``).

Monte Carlo on a simulated 2-D drive (speed and heading varying, white + random-walk position
error, independent white Doppler-like speed error): the choice is scored by the true RMSE of
the chosen queue against the exact speed of the simulated motion, which the criterion never
sees.
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from energy_model import reference_queue_size as exported
from energy_model.noise import reference_queue_size
from energy_model.velocity import velocity_series

DT = 1.0
QS = range(1, 16)


def _speed_fn(rng):
    p = rng.uniform(0.0, 2.0 * np.pi, 3)

    def speed(s):
        return (
            9.0
            + 4.0 * np.sin(2 * np.pi * s / 70.0 + p[0])
            + 2.0 * np.sin(2 * np.pi * s / 19.0 + p[1])
        )

    def heading(s):
        return 0.8 * np.sin(2 * np.pi * s / 150.0 + p[2])

    return speed, heading


def _drive(n, rng, *, sigma_white=0.5, rw_step=0.05):
    """True speed function, sample times and noisy East-North positions of a drive."""
    speed, heading = _speed_fn(rng)
    sub = 20
    tf = np.linspace(0.0, (n - 1) * DT, sub * (n - 1) + 1)
    vf, hf = speed(tf), heading(tf)
    h = tf[1] - tf[0]
    cols = []
    for comp in (vf * np.cos(hf), vf * np.sin(hf)):
        cols.append(np.concatenate([[0.0], np.cumsum(0.5 * (comp[1:] + comp[:-1]) * h)])[::sub])
    truth = np.column_stack(cols)
    err = rng.normal(0.0, sigma_white, truth.shape)
    err += np.cumsum(rng.normal(0.0, rw_step, truth.shape), axis=0)
    return speed, np.arange(n) * DT, truth + err


def _true_mse(positions, t, speed, qs=QS):
    """Mean squared error of each queue's speed against the exact speed at the queue centre,
    on the epochs the criterion scores (every candidate's full queue)."""
    top = max(qs)
    out = {}
    for Q in qs:
        v = velocity_series(positions, DT, Q)[top:]
        s = np.hypot(v[:, 0], v[:, 1])
        out[Q] = float(np.mean((s - speed(t[top:] - Q * DT / 2.0)) ** 2))
    return out


def _doppler(speed, t, rng, sigma):
    return np.abs(speed(t) + rng.normal(0.0, sigma, t.size))


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("sigma_white, rw_step", [(0.3, 0.02), (1.0, 0.1), (2.0, 0.0), (0.2, 0.2)])
def test_chosen_queue_true_rmse_near_best(seed, sigma_white, rw_step):
    rng = np.random.default_rng(1000 + seed)
    speed, t, pos = _drive(1200, rng, sigma_white=sigma_white, rw_step=rw_step)
    q, rms = reference_queue_size(pos, DT, _doppler(speed, t, rng, 0.2), qs=QS)
    mse = _true_mse(pos, t, speed)
    best = min(mse, key=mse.get)
    assert set(rms) == set(QS)
    assert np.sqrt(mse[q] / mse[best]) <= 1.04, (q, best)
    assert abs(q - best) <= 1


def test_choice_is_the_monte_carlo_argmin_in_a_clear_case():
    """Truth-side Monte Carlo: the MSE per Q averaged over 12 drives has a clear minimum
    (neighbours at least 3 % worse in RMSE); every drive's choice is that Q."""
    mse_sum = dict.fromkeys(QS, 0.0)
    choices = []
    for seed in range(12):
        rng = np.random.default_rng(seed)
        speed, t, pos = _drive(1200, rng)
        for Q, m in _true_mse(pos, t, speed).items():
            mse_sum[Q] += m
        choices.append(reference_queue_size(pos, DT, _doppler(speed, t, rng, 0.2), qs=QS)[0])
    q_mc = min(mse_sum, key=mse_sum.get)
    rmse = {Q: np.sqrt(m / 12) for Q, m in mse_sum.items()}
    assert 1 < q_mc < max(QS)
    assert min(rmse[q_mc - 1], rmse[q_mc + 1]) > 1.03 * rmse[q_mc]  # the case is clear
    assert choices == [q_mc] * 12


def test_criterion_is_true_mse_plus_half_the_reference_variance():
    """E[(s_Q - r~)^2] = MSE(Q) + var(d) * sum(kernel^2): 41/64 at the queue centre for every
    Q (the kernels of odd and even Q), 1 at the newest sample (no kernel)."""
    rng = np.random.default_rng(7)
    speed, t, pos = _drive(3000, rng)
    sd = 0.4
    r = speed(t) + rng.normal(0.0, sd, t.size)  # no clipping: speeds stay above 3 m/s
    assert r.min() > 0
    _, rms = reference_queue_size(pos, DT, r, qs=QS)
    mse = _true_mse(pos, t, speed)
    excess = np.array([rms[Q] ** 2 - mse[Q] for Q in QS])
    # the kernels are exact for cubics; what remains is the sample cross term
    assert_allclose(excess, sd**2 * 41 / 64, atol=0.008)
    assert np.ptp(excess) < 0.008  # odd and even Q alike: no parity preference, no trend
    _, rms_new = reference_queue_size(pos, DT, r, qs=QS, reference="newest")
    top = max(QS)
    for Q in (2, 5, 9):
        v = velocity_series(pos, DT, Q)[top:]
        s = np.hypot(v[:, 0], v[:, 1])
        assert_allclose(rms_new[Q], np.sqrt(np.mean((s - r[top:]) ** 2)), rtol=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_invariant_to_the_reference_noise_level(seed):
    """The choice does not move with the white reference noise (var(d) is the same for every
    Q); plain linear interpolation at the centre would favour odd queues."""
    rng = np.random.default_rng(50 + seed)
    speed, t, pos = _drive(1200, rng, sigma_white=0.3, rw_step=0.02)  # best Q is even (4)
    mse = _true_mse(pos, t, speed)
    best = min(mse, key=mse.get)
    assert best % 2 == 0
    noise = rng.standard_normal(t.size)
    picks = [
        reference_queue_size(pos, DT, np.abs(speed(t) + sd * noise), qs=QS)[0]
        for sd in (0.0, 0.1, 0.3, 0.6)
    ]
    assert picks == [best] * 4
    # the counterfactual: the same comparison with the reference linearly interpolated
    r = np.abs(speed(t) + 0.6 * noise)
    top = max(QS)
    i = np.arange(top, t.size)
    plain = {}
    for Q in QS:
        v = velocity_series(pos, DT, Q)[i]
        s = np.hypot(v[:, 0], v[:, 1])
        plain[Q] = np.mean((s - np.interp(i - Q / 2.0, np.arange(t.size), r)) ** 2)
    assert min(plain, key=plain.get) % 2 == 1


@pytest.mark.parametrize("scale", [0.95, 1.05])
def test_reference_biased_by_a_constant_factor(scale):
    """A reference reading 5 % low or high, r = c (v + d): the choice minimises
    MSE(Q) + 2 (1 - c) E[e_Q v] (docstring), computed here from the truth; a low reference
    moves it towards longer queues, a high one towards shorter, by at most one here, and the
    chosen queue's true RMSE stays within 10 % of the best."""
    top = max(QS)
    for seed in range(4):
        rng = np.random.default_rng(300 + seed)
        speed, t, pos = _drive(1200, rng, sigma_white=1.0, rw_step=0.1)
        q, _ = reference_queue_size(pos, DT, scale * _doppler(speed, t, rng, 0.2), qs=QS)
        mse = _true_mse(pos, t, speed)
        best = min(mse, key=mse.get)
        shifted = {}
        for Q in QS:
            v = velocity_series(pos, DT, Q)[top:]
            vc = speed(t[top:] - Q * DT / 2.0)
            e = np.hypot(v[:, 0], v[:, 1]) - vc
            shifted[Q] = mse[Q] + 2.0 * (1.0 - scale) * float(np.mean(e * vc))
        assert q == min(shifted, key=shifted.get), seed
        assert 0 <= (q - best) * np.sign(1.0 - scale) <= 1, (seed, q, best)
        assert np.sqrt(mse[q] / mse[best]) <= 1.10, (seed, q, best)


def test_one_axis_gaps_and_epochs():
    """1-D positions (speed = |v|); no queue straddles a gap of ``time_s``; ``epochs``
    restricts the scored epochs; the result equals a direct computation."""
    rng = np.random.default_rng(11)
    n = 400
    t = np.arange(n) * DT
    v_true = 8.0 + 2.0 * np.sin(2 * np.pi * t / 40.0)
    x = np.cumsum(v_true) * DT + rng.normal(0.0, 0.4, n)
    r = v_true + rng.normal(0.0, 0.1, n)
    qs = [1, 2, 3, 6]
    q, rms = reference_queue_size(x, DT, r, qs=qs)
    i = np.arange(6, n - 1)  # full queue of 6; Q = 1, 2 kernels reach one sample ahead
    # even Q: symmetric 5-point kernel, sum 1, zero second moment, sum of squares 41/64
    c2 = max(np.roots([70.0, 12.0, 23.0 / 64.0]))
    even = np.array([c2, -4 * c2, 1 + 6 * c2, -4 * c2, c2])
    assert_allclose([even.sum(), even @ np.arange(-2, 3) ** 2, even @ even], [1, 0, 41 / 64])
    for Q in qs:
        s = np.abs(velocity_series(x, DT, Q)[i])
        if Q % 2:  # cubic through the 4 samples around the centre, evaluated there
            c = i - (Q + 1) // 2
            ref = np.array(
                [
                    np.polyval(np.polyfit([-1.5, -0.5, 0.5, 1.5], r[k - 1 : k + 3], 3), 0.0)
                    for k in c
                ]
            )
        else:
            c = i - Q // 2
            ref = np.stack([r[c + k] for k in range(-2, 3)], axis=1) @ even
        assert_allclose(rms[Q], np.sqrt(np.mean((s - ref) ** 2)), rtol=1e-9)
    assert q == min(qs, key=rms.get)
    assert exported is reference_queue_size

    # a 3 s gap after sample 200 with a 500 m jump: a straddling queue would see it
    t_gap = t.copy()
    t_gap[200:] += 2.0
    x_gap = x.copy()
    x_gap[200:] += 500.0
    qg, rms_gap = reference_queue_size(x_gap, DT, r, qs=qs, time_s=t_gap)
    sq, cnt = dict.fromkeys(qs, 0.0), 0
    for lo, hi in ((0, 200), (200, n)):
        _, part = reference_queue_size(x_gap[lo:hi], DT, r[lo:hi], qs=qs)
        m = hi - lo - 7
        cnt += m
        for Q in qs:
            sq[Q] += part[Q] ** 2 * m
    for Q in qs:
        assert_allclose(rms_gap[Q], np.sqrt(sq[Q] / cnt), rtol=1e-12)
    assert max(rms_gap.values()) < 2.0

    mask = np.zeros(n, dtype=bool)
    mask[100:300] = True
    _, rms_mask = reference_queue_size(x, DT, r, qs=qs, epochs=mask)
    _, rms_cut = reference_queue_size(x[94:301], DT, r[94:301], qs=qs)
    for Q in qs:
        assert_allclose(rms_mask[Q], rms_cut[Q], rtol=1e-12)


def test_bad_input():
    n = 60
    x = np.cumsum(np.full((n, 2), 5.0), axis=0)
    r = np.full(n, 7.0)
    with pytest.raises(ValueError, match="reference_speed has 59 samples"):
        reference_queue_size(x, DT, r[:-1])
    with pytest.raises(ValueError, match="reference_speed contains NaN"):
        reference_queue_size(x, DT, np.where(np.arange(n) == 3, np.nan, r))
    with pytest.raises(ValueError, match="reference_speed must be a speed over ground >= 0"):
        reference_queue_size(x, DT, np.where(np.arange(n) == 3, -0.5, r))
    with pytest.raises(ValueError, match="reference_speed must be one-dimensional"):
        reference_queue_size(x, DT, np.ones((n, 2)))
    with pytest.raises(ValueError, match="positions contains NaN"):
        reference_queue_size(np.where(np.arange(n)[:, None] == 5, np.nan, x), DT, r)
    with pytest.raises(ValueError, match="qs must be a non-empty"):
        reference_queue_size(x, DT, r, qs=[])
    with pytest.raises(ValueError, match="qs must hold positive integers"):
        reference_queue_size(x, DT, r, qs=[0, 1, 2])
    with pytest.raises(ValueError, match="qs must hold positive integers"):
        reference_queue_size(x, DT, r, qs=[1, 2.5])
    with pytest.raises(
        ValueError, match=r"max\(qs\) = 60 and the reference kernel need at least 62"
    ):
        reference_queue_size(x, DT, r, qs=range(1, 61))
    with pytest.raises(ValueError, match="dt must be"):
        reference_queue_size(x, 0.0, r)
    with pytest.raises(ValueError, match="reference must be"):
        reference_queue_size(x, DT, r, reference="oldest")
    with pytest.raises(ValueError, match="time_s has 59 samples"):
        reference_queue_size(x, DT, r, time_s=np.arange(n - 1.0))
    with pytest.raises(ValueError, match="epochs must be a boolean array"):
        reference_queue_size(x, DT, r, epochs=np.ones(n))
    with pytest.raises(ValueError, match="epochs leaves no epoch"):
        reference_queue_size(x, DT, r, qs=[1, 2], epochs=np.zeros(n, dtype=bool))
    # gaps split the trace into runs shorter than the largest queue
    t = np.arange(n, dtype=float)
    t[30:] += 1.0
    with pytest.raises(ValueError, match="no run of 41 gap-free samples"):
        reference_queue_size(x, DT, r, qs=[40], time_s=t)
