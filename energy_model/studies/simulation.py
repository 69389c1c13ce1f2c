"""Trial simulator: the experimental design of the thesis, chapter 4.

Three terrains (grass, gravel, asphalt) x two target speeds (0.4, 1.0 m/s) x 9 trials. Each
trial is a straight line: standstill, acceleration, cruise, deceleration, standstill. Streams:

- GNSS fixes at 5 Hz: latitude, longitude, height around a site origin near the thesis's
  campus, with one of the positioning-error models below;
- electrical monitoring at 1 Hz: voltage and current of the two motors, with sensor noise;
- reference speed and position at 200 Hz (the thesis's EKF from odometry and IMU), with a
  small per-trial scale error and white noise.

Positioning-error models (error = GNSS - true position; ``mean_m``, ``std_m`` from Table 5.3
for the trial's terrain and speed; "along" is the direction of motion, "cross" its normal):

- ``"gaussian"``: i.i.d. N(0, std^2) on both axes (the thesis's modelling assumption);
- ``"biased"``: i.i.d. Gaussian with a constant along-track bias ``mean_m``;
- ``"uniform"``: i.i.d. uniform of std ``std_m`` (half-width ``sqrt(3) std``) plus the bias;
- ``"correlated"`` (default): the bias plus a first-order Gauss-Markov process (time constant
  ``GM_TAU_S``) plus white noise of std ``WHITE_STD_M[terrain]``, with
  ``sigma_gm^2 + sigma_white^2 = std_m^2`` so the total std is Table 5.3's.

The along-track error then has mean ``mean_m`` (zero for "gaussian") and std ``std_m``, which
is how Table 5.3 is read here (error of the GNSS fix against the reference along the line).

True vehicle: ``Km`` and ``Kv`` shared, from ``identify_parameters`` (non-linear least
squares of Eq. 3.2 with ``Kt`` per terrain) on the six (speed, power) means of Table 5.1. The
true ``Kt`` of each terrain *and speed* is then solved from ``P(v_table) = P_table`` exactly,
so that simulated mean powers match Table 5.1 (the real rolling force varies a little with
speed, which the 5-parameter model cannot represent: identification on simulated data leaves
residuals of the size the table leaves). Per trial, ``Kt`` varies so that the std of the
trial mean powers matches Table 5.1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..tractive import TractiveModel

TERRAINS = ("grass", "gravel", "asphalt")
SPEEDS_MPS = (0.4, 1.0)
ERROR_MODELS = ("gaussian", "biased", "uniform", "correlated")

# Table 5.1: (terrain, target speed) -> speed mean, std [m/s]; distance mean, std [m];
# power mean, std [W]; 9 trials per row.
TABLE_5_1 = {
    ("grass", 0.4): (0.39, 0.00, 71.74, 0.15, 78.79, 5.59),
    ("grass", 1.0): (0.96, 0.04, 88.99, 0.70, 102.03, 2.95),
    ("gravel", 0.4): (0.39, 0.01, 71.24, 0.65, 54.14, 3.64),
    ("gravel", 1.0): (0.96, 0.03, 89.11, 0.48, 79.66, 4.51),
    ("asphalt", 0.4): (0.38, 0.02, 71.45, 0.41, 47.06, 1.52),
    ("asphalt", 1.0): (0.95, 0.04, 88.92, 0.71, 75.49, 3.57),
}

# Table 5.3: GNSS error against the reference, mean and std [m].
TABLE_5_3 = {
    ("grass", 0.4): (1.80, 1.12),
    ("grass", 1.0): (2.62, 1.37),
    ("gravel", 0.4): (0.29, 1.45),
    ("gravel", 1.0): (4.68, 2.74),
    ("asphalt", 0.4): (7.16, 4.23),
    ("asphalt", 1.0): (8.98, 3.88),
}

# Shared true parameters: identify_parameters (non-linear least squares of Eq. 3.2, Kt per
# terrain) on the six means of Table 5.1 gives (Km, Kv, Kt_grass, Kt_gravel, Kt_asphalt) =
# (0.8481, 1.6978, 8.980, 7.548, 7.209), residuals -2.81, 2.39, 0.58, -0.49, 2.89, -2.39 W.
# Km is practically unidentifiable from two speeds per terrain: its 95 % interval is
# [0, 3645] W/N^2 and other points of the ridge (e.g. Km = 0.8472 from scipy's default
# least_squares) leave the same residuals to 1e-4 W. We take the identified point.
TRUE_KM = 0.8481  # [W/N^2]
TRUE_KV = 1.6978  # [N s^2/m^2]

# Correlated-error model: correlation time and white part (not given by the thesis: chosen
# as typical orders of magnitude, white part growing with sky obstruction as Fig. 5.7 shows).
GM_TAU_S = 600.0
WHITE_STD_M = {"grass": 0.02, "gravel": 0.05, "asphalt": 0.10}

# Site origins (campus of the thesis's trials, approximately) [deg, deg, m].
SITE_ORIGINS = {
    "grass": (-33.03455, -71.59590, 30.0),
    "gravel": (-33.03520, -71.59480, 32.0),
    "asphalt": (-33.03570, -71.59540, 31.0),
}

VEHICLE_MASS_KG = 50.0
DRIVETRAIN_EFFICIENCY = 0.8
ACCELERATION_MPS2 = 0.5
STANDSTILL_S = 2.0
REFERENCE_SPEED_NOISE_MPS = 0.01  # white noise of the 200 Hz reference speed
REFERENCE_SCALE_STD = 0.005  # per-trial odometry scale error (relative)
SPEED_FLUCTUATION_MPS = 0.01  # std of the smooth within-trial speed wander
POWER_RIPPLE_W = 3.0  # std of the 1 Hz power fluctuation (terrain roughness)
VOLTAGE_NOISE_V = 0.05
CURRENT_NOISE_A = 0.05
BATTERY_VOLTAGE_V = 25.2
BATTERY_RESISTANCE_OHM = 0.05


def _condition(terrain, speed_mps):
    if terrain not in TERRAINS:
        raise ValueError(f"terrain must be one of {TERRAINS}, got {terrain!r}")
    try:
        s = float(speed_mps)
    except (TypeError, ValueError):
        raise ValueError(f"speed_mps must be one of {SPEEDS_MPS}, got {speed_mps!r}") from None
    for target in SPEEDS_MPS:
        if abs(s - target) < 1e-9:
            return terrain, target
    raise ValueError(f"speed_mps must be one of {SPEEDS_MPS} (the trial design), got {speed_mps!r}")


def true_kt(terrain: str, speed_mps: float) -> float:
    """True rolling force of a terrain at a target speed, from ``P(v) = P`` of Table 5.1 [N].

    ``f = (-v + sqrt(v^2 + 4 Km P)) / (2 Km)``, ``Kt = f - Kv v^2`` (Eq. 3.2 solved for Kt).
    """
    terrain, target = _condition(terrain, speed_mps)
    v, _, _, _, p, _ = TABLE_5_1[(terrain, target)]
    f = (-v + np.sqrt(v * v + 4.0 * TRUE_KM * p)) / (2.0 * TRUE_KM)
    return float(f - TRUE_KV * v * v)


def true_model(terrain: str, speed_mps: float) -> TractiveModel:
    """The simulator's true tractive model for a terrain and target speed."""
    return TractiveModel(Km=TRUE_KM, Kv=TRUE_KV, Kt=true_kt(terrain, speed_mps))


def gauss_markov(n: int, dt: float, sigma: float, tau: float, rng) -> np.ndarray:
    """First-order Gauss-Markov process, stationary from the first sample.

    ``x_k = rho x_{k-1} + sqrt(1 - rho^2) sigma w_k``, ``rho = exp(-dt / tau)``,
    ``x_0 ~ N(0, sigma^2)``.

    Parameters
    ----------
    n : int
        Number of samples.
    dt : float
        Sampling interval [s].
    sigma : float
        Stationary std [same unit as the output].
    tau : float
        Correlation time [s].
    rng : numpy.random.Generator
        Random source.

    Returns
    -------
    numpy.ndarray
        Samples, shape ``(n,)``.
    """
    if sigma < 0 or not np.isfinite(sigma):
        raise ValueError(f"sigma must be a finite non-negative number, got {sigma!r}")
    if tau <= 0 or not np.isfinite(tau):
        raise ValueError(f"tau must be a finite positive number, got {tau!r}")
    rho = float(np.exp(-dt / tau))
    w = rng.normal(0.0, sigma * np.sqrt(1.0 - rho * rho), n)
    if n:
        w[0] = rng.normal(0.0, sigma)
    return _ar1(w, rho, dt / tau)


def _ar1(w: np.ndarray, rho: float, decay_per_step: float) -> np.ndarray:
    """``x_k = rho x_{k-1} + w_k`` (``x_0 = w_0``) without a Python loop per sample.

    Within a block starting at ``s``: ``x_{s+i} = rho^i (rho x_{s-1} + sum_{j<=i} rho^-j
    w_{s+j})``; blocks are short enough that ``rho^-i`` stays below 1e3 (no loss of
    precision beyond ~1e-13 relative).
    """
    n = w.size
    x = np.empty(n)
    block = max(1, int(np.log(1e3) / decay_per_step))
    prev = 0.0
    for s in range(0, n, block):
        seg = w[s : s + block]
        i = np.arange(seg.size)
        up = rho ** (-i)
        x[s : s + seg.size] = rho**i * (rho * prev + np.cumsum(seg * up))
        prev = x[s + seg.size - 1]
    return x


def positioning_error(n, dt, terrain, speed_mps, error_model, rng):
    """Along-track and cross-track GNSS error of one trial (module docstring) [m].

    Returns
    -------
    along_m, cross_m, up_m : numpy.ndarray
        Error components, shape ``(n,)`` each.
    """
    terrain, target = _condition(terrain, speed_mps)
    mean, std = TABLE_5_3[(terrain, target)]
    if error_model == "gaussian":
        return rng.normal(0.0, std, n), rng.normal(0.0, std, n), rng.normal(0.0, std, n)
    if error_model == "biased":
        return mean + rng.normal(0.0, std, n), rng.normal(0.0, std, n), rng.normal(0.0, std, n)
    if error_model == "uniform":
        h = np.sqrt(3.0) * std
        return mean + rng.uniform(-h, h, n), rng.uniform(-h, h, n), rng.uniform(-h, h, n)
    if error_model == "correlated":
        sw = WHITE_STD_M[terrain]
        sc = float(np.sqrt(std * std - sw * sw))
        comps = [gauss_markov(n, dt, sc, GM_TAU_S, rng) + rng.normal(0.0, sw, n) for _ in range(3)]
        return mean + comps[0], comps[1], comps[2]
    raise ValueError(f"error_model must be one of {ERROR_MODELS}, got {error_model!r}")


@dataclass(frozen=True)
class Trial:
    """One simulated trial: the recorded streams and, for checking, the truth.

    Parameters
    ----------
    terrain : str
        ``"grass"``, ``"gravel"`` or ``"asphalt"``.
    target_speed_mps : float
        Commanded cruise speed [m/s].
    index : int
        Trial number within its condition.
    error_model : str
        Positioning-error model of the GNSS stream.
    origin : tuple of float
        Site origin ``(lat_deg, lon_deg, height_m)`` of the true path's ENU frame.
    heading_rad : float
        Direction of travel, counter-clockwise from east [rad].
    gnss_time_s, lat_deg, lon_deg, height_m : numpy.ndarray
        GNSS fixes at 5 Hz [s, deg, deg, m].
    ref_time_s, ref_speed_mps : numpy.ndarray
        Reference (EKF) speed at 200 Hz [s, m/s].
    ref_position_enu_m : numpy.ndarray
        Reference position, shape ``(n, 2)``, east/north in the origin's frame [m].
    elec_time_s : numpy.ndarray
        Electrical monitoring times at 1 Hz [s].
    voltage_v, current_a : numpy.ndarray
        Voltage and current of the two motors, shape ``(n, 2)`` [V, A].
    true_speed_mps : numpy.ndarray
        True speed at ``ref_time_s`` [m/s].
    gnss_error_along_m, gnss_error_cross_m : numpy.ndarray
        True GNSS error along and across the direction of motion [m].
    true_kt_n : float
        True rolling force of this trial [N] (``Km``, ``Kv`` are ``TRUE_KM``, ``TRUE_KV``).
    """

    terrain: str
    target_speed_mps: float
    index: int
    error_model: str
    origin: tuple
    heading_rad: float
    gnss_time_s: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    height_m: np.ndarray
    ref_time_s: np.ndarray
    ref_speed_mps: np.ndarray
    ref_position_enu_m: np.ndarray
    elec_time_s: np.ndarray
    voltage_v: np.ndarray
    current_a: np.ndarray
    true_speed_mps: np.ndarray
    gnss_error_along_m: np.ndarray
    gnss_error_cross_m: np.ndarray
    true_kt_n: float

    @property
    def electrical_power_w(self) -> np.ndarray:
        """Sum over the two motors of voltage x current, the thesis's ground truth [W]."""
        return np.sum(self.voltage_v * self.current_a, axis=1)

    @property
    def true_model(self) -> TractiveModel:
        """The trial's true tractive model."""
        return TractiveModel(Km=TRUE_KM, Kv=TRUE_KV, Kt=self.true_kt_n)


def _rng(seed, rng):
    if rng is not None and seed is not None:
        raise ValueError("give either seed or rng, not both")
    if rng is not None:
        if not isinstance(rng, np.random.Generator):
            raise ValueError("rng must be a numpy.random.Generator")
        return rng
    return np.random.default_rng(seed)


def _speed_profile(t, v_cruise, t_cruise, rng):
    """True speed: standstill, ramp up, cruise with a small wander, ramp down, standstill."""
    t_acc = v_cruise / ACCELERATION_MPS2
    t1 = STANDSTILL_S
    t2 = t1 + t_acc
    t3 = t2 + t_cruise
    t4 = t3 + t_acc
    v = np.interp(t, [0.0, t1, t2, t3, t4, t4 + STANDSTILL_S], [0, 0, v_cruise, v_cruise, 0, 0])
    # smooth wander of the speed controller during the cruise: a sum of 4 sinusoids of
    # random period (5-30 s) and phase, total std SPEED_FLUCTUATION_MPS
    periods = rng.uniform(5.0, 30.0, 4)
    phases = rng.uniform(0.0, 2.0 * np.pi, 4)
    amp = SPEED_FLUCTUATION_MPS * np.sqrt(2.0 / 4.0)
    wander = amp * np.sin(2.0 * np.pi * t[:, None] / periods + phases).sum(axis=1)
    envelope = np.clip(v / v_cruise, 0.0, 1.0)
    return np.maximum(v + wander * envelope, 0.0), t4 + STANDSTILL_S


def simulate_trial(
    terrain: str,
    speed_mps: float,
    *,
    seed=None,
    rng=None,
    error_model: str = "correlated",
    index: int = 0,
    gnss_rate_hz: float = 5.0,
    elec_rate_hz: float = 1.0,
    ref_rate_hz: float = 200.0,
) -> Trial:
    """Simulate one trial of the chapter-4 design.

    Parameters
    ----------
    terrain : str
        ``"grass"``, ``"gravel"`` or ``"asphalt"``.
    speed_mps : float
        Target speed, 0.4 or 1.0 [m/s].
    seed : int, optional
        Seed of a fresh ``numpy.random.Generator`` (or pass ``rng``).
    rng : numpy.random.Generator, optional
        Random source.
    error_model : str
        ``"gaussian"``, ``"biased"``, ``"uniform"`` or ``"correlated"``.
    index : int
        Trial number recorded in the result.
    gnss_rate_hz, elec_rate_hz, ref_rate_hz : float
        Stream rates [Hz].

    Returns
    -------
    Trial
    """
    from ..gnss import enu_to_geodetic

    terrain, target = _condition(terrain, speed_mps)
    if error_model not in ERROR_MODELS:
        raise ValueError(f"error_model must be one of {ERROR_MODELS}, got {error_model!r}")
    for name, rate in (
        ("gnss_rate_hz", gnss_rate_hz),
        ("elec_rate_hz", elec_rate_hz),
        ("ref_rate_hz", ref_rate_hz),
    ):
        if not np.isfinite(rate) or rate <= 0:
            raise ValueError(f"{name} must be a finite positive number, got {rate!r}")
    g = _rng(seed, rng)
    v_mean, v_std, d_mean, _, p_mean, p_std = TABLE_5_1[(terrain, target)]
    v_cruise = max(0.05, v_mean + v_std * g.standard_normal())
    t_cruise = d_mean / v_mean  # about 900 / 450 GNSS fixes at 5 Hz, as in the thesis

    # per-trial rolling force: the spread of trial mean powers of Table 5.1
    kt0 = true_kt(terrain, target)
    m0 = TractiveModel(Km=TRUE_KM, Kv=TRUE_KV, Kt=kt0)
    dp_dkt = 2.0 * TRUE_KM * m0.force(v_mean) + v_mean
    eps = 1e-4
    dp_dv = (m0.power(v_mean + eps) - m0.power(v_mean - eps)) / (2 * eps)
    ripple_of_mean = POWER_RIPPLE_W / np.sqrt(t_cruise * elec_rate_hz)
    var_kt = max(p_std**2 - (dp_dv * v_std) ** 2 - ripple_of_mean**2, 0.0)
    kt = kt0 + np.sqrt(var_kt) / dp_dkt * g.standard_normal()
    model = TractiveModel(Km=TRUE_KM, Kv=TRUE_KV, Kt=kt)

    # true motion at the reference rate
    dt_ref = 1.0 / ref_rate_hz
    t_end_guess = 2 * STANDSTILL_S + 2 * v_cruise / ACCELERATION_MPS2 + t_cruise
    t_ref = np.arange(0.0, t_end_guess, dt_ref)
    v_true, _ = _speed_profile(t_ref, v_cruise, t_cruise, g)
    s_true = np.concatenate([[0.0], np.cumsum(0.5 * (v_true[1:] + v_true[:-1]) * dt_ref)])
    heading = float(g.uniform(0.0, 2.0 * np.pi))
    u = np.array([np.cos(heading), np.sin(heading)])
    un = np.array([-u[1], u[0]])
    start = g.uniform(-20.0, 20.0, 2)

    # reference (EKF): scale error and white noise on speed; position from the same scale
    scale = 1.0 + REFERENCE_SCALE_STD * g.standard_normal()
    ref_speed = np.maximum(
        scale * v_true + REFERENCE_SPEED_NOISE_MPS * g.standard_normal(t_ref.size), 0.0
    )
    ref_pos = start + np.outer(scale * s_true, u)

    # GNSS at 5 Hz with a random phase
    dt_g = 1.0 / gnss_rate_hz
    t_g = np.arange(g.uniform(0.0, dt_g), t_ref[-1], dt_g)
    s_g = np.interp(t_g, t_ref, s_true)
    along, cross, up = positioning_error(t_g.size, dt_g, terrain, target, error_model, g)
    enu = start + np.outer(s_g + along, u) + np.outer(cross, un)
    origin = SITE_ORIGINS[terrain]
    lat, lon, h = enu_to_geodetic(enu[:, 0], enu[:, 1], up, origin=origin)

    # electrical monitoring at 1 Hz: steady power + inertial power + ripple, split on 2 motors
    dt_e = 1.0 / elec_rate_hz
    t_e = np.arange(g.uniform(0.0, dt_e), t_ref[-1], dt_e)
    v_e = np.interp(t_e, t_ref, v_true)
    a_ref = np.gradient(v_true, dt_ref)
    a_e = np.interp(t_e, t_ref, a_ref)
    moving = v_e > 1e-3
    p = np.where(moving, model.power(v_e), 0.0)
    p = p + VEHICLE_MASS_KG * a_e * v_e / DRIVETRAIN_EFFICIENCY
    p = p + np.where(moving, POWER_RIPPLE_W * g.standard_normal(t_e.size), 0.0)
    share = 0.5 + 0.02 * g.standard_normal()
    p_motor = np.column_stack([share * p, (1.0 - share) * p])
    volt = BATTERY_VOLTAGE_V - BATTERY_RESISTANCE_OHM * p_motor.sum(axis=1) / BATTERY_VOLTAGE_V
    volt = np.repeat(volt[:, None], 2, axis=1)
    curr = p_motor / volt
    volt_meas = volt + VOLTAGE_NOISE_V * g.standard_normal(volt.shape)
    curr_meas = curr + CURRENT_NOISE_A * g.standard_normal(curr.shape)

    return Trial(
        terrain=terrain,
        target_speed_mps=target,
        index=int(index),
        error_model=error_model,
        origin=origin,
        heading_rad=heading,
        gnss_time_s=t_g,
        lat_deg=lat,
        lon_deg=lon,
        height_m=h,
        ref_time_s=t_ref,
        ref_speed_mps=ref_speed,
        ref_position_enu_m=ref_pos,
        elec_time_s=t_e,
        voltage_v=volt_meas,
        current_a=curr_meas,
        true_speed_mps=v_true,
        gnss_error_along_m=along,
        gnss_error_cross_m=cross,
        true_kt_n=float(kt),
    )


def simulate_campaign(
    seed: int = 0,
    *,
    error_model: str = "correlated",
    trials_per_condition: int = 9,
    terrains=TERRAINS,
    speeds_mps=SPEEDS_MPS,
) -> list[Trial]:
    """Simulate the whole campaign: terrains x speeds x trials (54 trials by default).

    Each trial draws from its own generator spawned from ``numpy.random.SeedSequence(seed)``,
    so a trial does not change when others are added.

    Parameters
    ----------
    seed : int
        Campaign seed.
    error_model : str
        Positioning-error model for every trial.
    trials_per_condition : int
        Trials per terrain and speed.
    terrains, speeds_mps : sequence
        Conditions to simulate.

    Returns
    -------
    list of Trial
    """
    if isinstance(trials_per_condition, bool) or not isinstance(
        trials_per_condition, (int, np.integer)
    ):
        raise ValueError(
            f"trials_per_condition must be a positive integer, got {trials_per_condition!r}"
        )
    if trials_per_condition < 1:
        raise ValueError(
            f"trials_per_condition must be a positive integer, got {trials_per_condition!r}"
        )
    conditions = [(t, s) for t in terrains for s in speeds_mps]
    for t, s in conditions:
        _condition(t, s)
    children = np.random.SeedSequence(seed).spawn(len(conditions) * trials_per_condition)
    trials = []
    k = 0
    for terrain, speed in conditions:
        for i in range(trials_per_condition):
            trials.append(
                simulate_trial(
                    terrain,
                    speed,
                    rng=np.random.default_rng(children[k]),
                    error_model=error_model,
                    index=i,
                )
            )
            k += 1
    return trials
