"""Trip energy and average power from GNSS alone (latitude, longitude, elevation, time).

Pipeline (:func:`gnss_kinematics`), built for what real loggers do:

1. **Held positions.** A receiver (or logger) that repeats its last fix while standing still,
   or while no new fix arrived, writes rows whose (lat, lon) equal the previous row's. They
   carry no new information: only the rows where the position changed are kept as fixes
   (for MOTIVES trips this reproduces the ``gnss_new`` channel, which is not needed).
2. **Latency.** Fix ``k`` is placed at ``time_s[k] - gnss_lag_s`` (MOTIVES positions lag CAN
   speed by about 0.13 s; default 0).
3. **Along-track distance.** Fixes go to the local East-North-Up plane
   (:func:`energy_model.gnss.geodetic_to_enu`); the cumulative chord length ``s`` between
   fixes is the one-dimensional position (the thesis projects on the direction of motion;
   a real route turns, the path length does not care). Tangential speed and acceleration
   are its first and second time derivatives, with no centripetal part. Where the steps are
   short against the positioning noise (fast sampling, slow motion) a chord's length is
   biased upwards by the noise across the track (28 % at 1 m steps and 0.5 m noise); then
   each step is projected on the direction of a secant at least 20 noise stds long
   (:func:`_fix_distances`, :func:`_secant_span`). On 1 Hz car logs the chords are kept.
4. **Gaps.** ``s`` is interpolated linearly onto a regular grid of the trace's nominal step:
   a stop (positions held, tiny displacement) gives a near-zero speed, a dropout while moving
   gives the mean speed across it.
5. **Timing glitches (optional; by default on for steps of 1 s or more).** Fix instants
   jitter inside their 1 s log bins, so a chord sometimes spans 0.3 s or 2 s while its
   time stamps say 1 s: a spike of the per-step increment ``u = diff(s)``. A Hampel filter
   replaces increments further than ``glitch_threshold`` scaled MADs (and more than 0.5 m)
   from the median of the 5 nearest by that median, then all increments are rescaled so the
   total distance is unchanged.
6. **Velocity and acceleration** by the optimal backward differences over a queue
   (:func:`energy_model.velocity.velocity_series`, Eq. 3.37, and
   :func:`energy_model.acceleration.acceleration_series`), each referred to its queue
   centre (``Q dt/2`` before the newest sample) and interpolated to the trace times. ``Q``
   comes from :func:`energy_model.noise.auto_queue_size` unless given, or, with
   ``q_reference`` naming a speed channel of the trace (a receiver's Doppler speed over
   ground, an on-board speed), from :func:`energy_model.noise.reference_queue_size`: the
   queue whose speed is closest (RMS) to that independent measurement (:func:`_reference_q`).
7. **Grade** from elevation over distance (:func:`energy_model.grade.grade_from_elevation`;
   elevation integer metres updating every 2-5 s is smoothed over ``grade_window_m``).

:func:`estimate_trip_energy` feeds these into the extended model
(:func:`energy_model.power.battery_power`) and integrates the per-sample power over the
time the trace covers, ``[t_0, t_end]`` with ``t_end = t_{n-1} + dt_nominal``:
``E = sum_i P_i dt_i / 3600`` [Wh], ``dt_i`` the time to the next sample and the nominal
(median) step for the last one (:func:`sample_intervals`; a 1 Hz binned trip of ``n`` rows
lasts ``n`` seconds, as its measured energy ``sum P_i * 1 s`` does). ``duration_s`` is
``t_end - t_0 = sum dt_i`` and the average power ``E / duration_s``. Every sample, the first
and last included, gets the power of an estimate of the motion: before the first and after
the last queue centre the nearest estimate is held (a trip ending at constant speed keeps
that speed to its last sample).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .grade import grade_from_elevation
from .power import battery_power, unbiased_battery_power
from .trace import Trace
from .vehicle import parse_vehicle

__all__ = [
    "GnssKinematics",
    "TripEstimate",
    "METHODS",
    "Q_RULES",
    "MOTIVES_SETTINGS",
    "gnss_kinematics",
    "can_kinematics",
    "estimate_trip_energy",
    "energy_from_kinematics",
    "gnss_distance_m",
    "rescale_kinematics",
    "acceleration_variance_target",
    "sample_intervals",
]

METHODS = ("proposed", "two_point", "unbiased", "can_speed")

#: How the velocity queue ``Q`` of a result was chosen (``GnssKinematics.q_rule``).
Q_RULES = ("given", "noise", "reference", "none")

# The settings the 5-fold cross-validation on the MOTIVES road trips chose inside its training
# folds (4 of 5 folds, seed 0; see energy_model.validation): automatic velocity queue,
# acceleration queue banded by speed, no glitch filter, the data set's 0.13 s position lag.
# For 1 Hz binned car logs like MOTIVES; the defaults of estimate_trip_energy stay generic.
MOTIVES_SETTINGS = {
    "Q": None,
    "acceleration_Q": ((8.0, 4), (18.0, 7), (float("inf"), 10)),
    "repair_glitches": False,
    "gnss_lag_s": 0.13,
}


@dataclass(frozen=True)
class GnssKinematics:
    """Speed, acceleration and grade of a trip at the trace's sample times.

    Parameters
    ----------
    time_s : numpy.ndarray
        The trace's sample times [s].
    distance_m : numpy.ndarray
        Cumulative along-track distance [m].
    speed_mps : numpy.ndarray
        Speed over ground, >= 0 [m/s].
    acceleration_mps2 : numpy.ndarray
        Tangential acceleration [m/s^2].
    slope_rad : numpy.ndarray
        Road grade angle [rad] (0 without elevation).
    Q : int
        Queue size of the velocity estimate (0 when not from positions) [-].
    acceleration_Q : int
        Queue size of the acceleration estimate [-].
    noise_sigma_m : float
        White positioning-noise std of the along-track distance (NaN when not estimated) [m].
    sigma_v_mps : float
        Predicted std of the speed estimate (NaN when not estimated) [m/s].
    sigma_a_mps2 : float
        Predicted std of the acceleration estimate, white part (NaN when not estimated)
        [m/s^2].
    n_fixes : int
        Distinct positions used [-].
    n_glitches : int
        Increments replaced by the timing-glitch filter [-].
    q_rule : str
        How ``Q`` was chosen (:data:`Q_RULES`): ``"given"`` (by the caller, or fixed by the
        method), ``"noise"`` (:func:`energy_model.noise.auto_queue_size`, noise estimate
        alone), ``"reference"`` (:func:`energy_model.noise.reference_queue_size` against the
        ``q_reference`` speed channel) or ``"none"`` (no queue: speed from the ``speed_mps``
        channel, or a trace that never moved).
    """

    time_s: np.ndarray
    distance_m: np.ndarray
    speed_mps: np.ndarray
    acceleration_mps2: np.ndarray
    slope_rad: np.ndarray
    Q: int
    acceleration_Q: int
    noise_sigma_m: float
    sigma_v_mps: float
    sigma_a_mps2: float
    n_fixes: int
    n_glitches: int
    q_rule: str = "given"


@dataclass(frozen=True)
class TripEstimate:
    """Estimated energy of one trip.

    Parameters
    ----------
    energy_wh : float
        Battery energy over the trip, positive = consumed [Wh].
    average_power_w : float
        ``energy_wh * 3600 / duration_s`` [W].
    time_s : numpy.ndarray
        Sample times [s].
    speed_mps : numpy.ndarray
        Speed used per sample [m/s].
    power_w : numpy.ndarray
        Battery power per sample [W].
    distance_m : float
        Trip distance [m].
    Q : int
        Velocity queue size (0 for ``can_speed``) [-].
    noise_sigma_m : float
        Estimated white positioning noise (NaN for ``can_speed``) [m].
    method : str
        ``proposed``, ``two_point``, ``unbiased`` or ``can_speed``.
    duration_s : float
        Time covered, ``t_end - t_0 = sum dt_i`` (:func:`sample_intervals`; ``t_{n-1} - t_0``
        plus the nominal step) [s].
    acceleration_mps2 : numpy.ndarray
        Acceleration used per sample [m/s^2].
    slope_rad : numpy.ndarray
        Grade angle used per sample [rad].
    q_rule : str
        How ``Q`` was chosen, as :attr:`GnssKinematics.q_rule` (:data:`Q_RULES`).
    """

    energy_wh: float
    average_power_w: float
    time_s: np.ndarray
    speed_mps: np.ndarray
    power_w: np.ndarray
    distance_m: float
    Q: int
    noise_sigma_m: float
    method: str
    duration_s: float
    acceleration_mps2: np.ndarray
    slope_rad: np.ndarray
    q_rule: str = "given"


def _check_trace(trace) -> Trace:
    if not isinstance(trace, Trace):
        raise ValueError(f"trace must be an energy_model.trace.Trace, got {type(trace).__name__}")
    if len(trace) < 3:
        raise ValueError(f"trace has {len(trace)} samples; at least 3 are needed")
    return trace


def _nominal_step(t: np.ndarray) -> float:
    return float(np.median(np.diff(t)))


def _distinct_fixes(trace: Trace) -> np.ndarray:
    """Indices of rows whose (lat, lon) differ from the previous row's (first row kept)."""
    lat, lon = trace.lat_deg, trace.lon_deg
    changed = (np.diff(lat) != 0) | (np.diff(lon) != 0)
    return np.flatnonzero(np.r_[True, changed])


def _fix_distances(trace: Trace, idx: np.ndarray, span: int = 0) -> np.ndarray:
    """Cumulative along-track distance of the fixes ``idx`` [m].

    ``span = 0``: chord lengths ``|r_{k+1} - r_k|``. ``span = h >= 1``: each step projected on
    the direction of the wider secant ``r_{k+1+h} - r_{k-h}`` (indices clipped to the trace),
    ``ds_k = (r_{k+1} - r_k) . u_k``. A chord's length is biased upwards by the noise across
    the track (``E|d + e| ~ d + sigma_c^2 / d`` per step, 28 % at 1 m steps and 0.5 m
    noise); the projection has that noise in first order only (zero mean), and the
    direction error ``phi`` of a secant of length ``L`` costs ``phi^2/2 ~ sigma^2/L^2``.
    """
    from .gnss import geodetic_to_enu

    east, north, _ = geodetic_to_enu(trace.lat_deg[idx], trace.lon_deg[idx])
    de, dn = np.diff(east), np.diff(north)
    if span <= 0 or idx.size < 3:
        return np.r_[0.0, np.cumsum(np.hypot(de, dn))]
    k = np.arange(idx.size - 1)
    hi = np.minimum(k + 1 + span, idx.size - 1)
    lo = np.maximum(k - span, 0)
    ue, un = east[hi] - east[lo], north[hi] - north[lo]
    norm = np.hypot(ue, un)
    with np.errstate(invalid="ignore", divide="ignore"):
        proj = np.where(norm > 0, (de * ue + dn * un) / norm, 0.0)
    # No clipping at zero: a negative projected step is along-track noise, and rectifying it
    # would bias the distance upwards again.
    return np.r_[0.0, np.cumsum(proj)]


# The secant used for the direction of motion must be this many times longer than the
# positioning noise (direction error ~ sigma/L, length bias ~ (sigma/L)^2 < 0.25 %).
_SECANT_OVER_NOISE = 20.0
_MAX_SECANT_SPAN = 25


def _secant_span(trace: Trace, idx: np.ndarray, dt: float) -> int:
    """Half-width ``h`` of the secant giving the direction of motion (see :func:`_fix_distances`).

    0 (plain chords) when the median moving chord is at least ``_SECANT_OVER_NOISE`` times
    the white noise of the planar fixes (:func:`energy_model.noise.estimate_position_noise`,
    quadratic local fits, east and north pooled); otherwise the smallest ``h`` whose median
    secant over ``2h + 1`` steps is that long (at most ``_MAX_SECANT_SPAN``).
    """
    from .gnss import geodetic_to_enu
    from .noise import estimate_position_noise

    if idx.size < 15:
        return 0
    east, north, _ = geodetic_to_enu(trace.lat_deg[idx], trace.lon_deg[idx])
    xy = np.column_stack([east, north])
    try:
        sigma = estimate_position_noise(xy, dt, max_window=min(12, idx.size // 3), degree=2)
    except ValueError:
        return 0
    need = _SECANT_OVER_NOISE * sigma.sigma_white_m
    chords = np.hypot(np.diff(east), np.diff(north))
    moving = chords > 0
    if not moving.any() or np.median(chords[moving]) >= need:
        return 0
    for h in range(1, _MAX_SECANT_SPAN + 1):
        if 2 * h + 2 > idx.size:
            return h - 1
        sec = np.hypot(
            east[2 * h + 1 :] - east[: -2 * h - 1], north[2 * h + 1 :] - north[: -2 * h - 1]
        )
        sec = sec[sec > 0]
        if sec.size and np.median(sec) >= need:
            return h
    return _MAX_SECANT_SPAN


def gnss_distance_m(trace: Trace) -> float:
    """Path length of a trace: sum of chords between successive distinct fixes [m]."""
    trace = _check_trace(trace)
    idx = _distinct_fixes(trace)
    if idx.size < 2:
        return 0.0
    return float(_fix_distances(trace, idx)[-1])


def rescale_kinematics(kin: GnssKinematics, scale: float) -> GnssKinematics:
    """Kinematics on another speed scale: speed, acceleration and distance times ``scale``.

    A vehicle calibrated on its on-board speed has ``Kv`` and ``Kt`` referred to that speed's
    scale; GNSS speeds of the same drives differ from it by a near-constant factor (on the
    MOTIVES car GNSS tracks are 0.8-1.5 % longer than the integrated on-board speed). With
    ``scale = sum on-board distance / sum GNSS distance`` over the calibration trips
    (:attr:`energy_model.calibration.CalibrationResult.gnss_speed_scale`), GNSS kinematics
    are mapped onto the calibration's scale before the model is evaluated. The grade
    (a ratio of heights to distance) and the times are kept; the predicted stds scale too.

    Parameters
    ----------
    kin : GnssKinematics
        Kinematics from :func:`gnss_kinematics`.
    scale : float
        Speed factor, ``0.5 < scale < 2`` [-].
    """
    c = float(scale)
    if not np.isfinite(c) or not 0.5 < c < 2.0:
        raise ValueError(f"speed_scale must be a factor between 0.5 and 2, got {scale!r}")
    if c == 1.0:
        return kin
    return replace(
        kin,
        distance_m=kin.distance_m * c,
        speed_mps=kin.speed_mps * c,
        acceleration_mps2=kin.acceleration_mps2 * c,
        sigma_v_mps=kin.sigma_v_mps * c,
        sigma_a_mps2=kin.sigma_a_mps2 * c,
    )


def _hampel_increments(u: np.ndarray, threshold: float, half_window: int = 2):
    """Replace outlying increments by the local median; keep the total (module docstring)."""
    from scipy.ndimage import median_filter

    size = 2 * half_window + 1
    med = median_filter(u, size=size, mode="nearest")
    mad = median_filter(np.abs(u - med), size=size, mode="nearest")
    bad = np.abs(u - med) > np.maximum(threshold * 1.4826 * mad, 0.5)
    out = np.where(bad, med, u)
    total, new_total = u.sum(), out.sum()
    if new_total > 0:
        out = out * (total / new_total)
    return out, int(bad.sum())


def _grade(trace: Trace, distance: np.ndarray, grade_window_m: float) -> np.ndarray:
    if trace.elevation_m is None:
        return np.zeros_like(distance)
    return grade_from_elevation(distance, trace.elevation_m, window_m=grade_window_m)


def _check_schedule(schedule) -> tuple:
    """``((max_speed_mps, Qa), ...)`` with increasing bounds, the last one infinite."""
    try:
        pairs = tuple((float(u), q) for u, q in schedule)
    except (TypeError, ValueError):
        raise ValueError(
            "acceleration_Q must be an integer >= 2, None, or a sequence of "
            f"(max_speed_mps, Qa) pairs; got {schedule!r}"
        ) from None
    if not pairs:
        raise ValueError("acceleration_Q schedule is empty")
    bounds = [u for u, _ in pairs]
    if any(b <= a for a, b in zip(bounds[:-1], bounds[1:], strict=True)) or bounds[-1] != np.inf:
        raise ValueError(
            f"acceleration_Q schedule bounds must increase and end with inf [m/s], got {bounds!r}"
        )
    for _, q in pairs:
        _check_queue_arg("acceleration_Q schedule entry", q, 2)
    return tuple((u, int(q)) for u, q in pairs)


def _check_queue_arg(label: str, Q, minimum: int):
    if Q is None:
        return None
    if isinstance(Q, bool) or not isinstance(Q, (int, np.integer)) or Q < minimum:
        raise ValueError(f"{label} must be an integer >= {minimum} or None, got {Q!r}")
    return int(Q)


def _check_q_reference(trace: Trace, q_reference, Q) -> np.ndarray | None:
    """The speed channel named by ``q_reference`` [m/s], checked (None when not asked for)."""
    if q_reference is None:
        return None
    available = sorted(trace.channels)
    if not isinstance(q_reference, str) or q_reference not in trace.channels:
        raise ValueError(
            f"q_reference must name a speed channel of the trace, got {q_reference!r}; "
            f"available channels: {', '.join(available) if available else 'none'}"
        )
    if Q is not None:
        raise ValueError(
            f"give either Q (a fixed queue) or q_reference (a queue chosen against the "
            f"{q_reference!r} channel), not both; got Q={Q!r}"
        )
    r = np.asarray(trace.channels[q_reference], dtype=float)
    if not np.all(np.isfinite(r)):
        bad = int(np.flatnonzero(~np.isfinite(r))[0])
        raise ValueError(
            f"q_reference channel {q_reference!r} has NaN or infinite values (first at sample "
            f"{bad}); a reference speed must be finite"
        )
    if np.any(r < 0):
        bad = int(np.flatnonzero(r < 0)[0])
        raise ValueError(
            f"q_reference channel {q_reference!r} must be a speed over ground >= 0 [m/s]; "
            f"{r[bad]!r} at sample {bad}"
        )
    return r


# Largest candidate queue of the reference choice (as energy_model.gsdc's check) [-].
_MAX_REFERENCE_QUEUE = 20


def _reference_q(s_grid, grid, dt, time_s, speed, t_fix, label: str) -> int:
    """Velocity queue chosen against an independent speed channel on the pipeline's grid.

    The channel, given at the trace times ``time_s`` (as measured, without the position lag),
    is interpolated linearly to the grid instants ``grid`` (``t_fix - gnss_lag_s`` based, the
    instants the along-track distances ``s_grid`` are placed at), and
    :func:`energy_model.noise.reference_queue_size` picks the queue of least RMS speed
    difference at the queue centre, over ``Q = 1 .. min(20, m - 2)`` (``m`` grid samples;
    queue and centre kernel need ``Q + 2`` samples). Scored are the grid epochs whose queue
    and kernel reach (``max(Q) + 2`` samples back, 2 ahead) lies inside the trace's time span
    and has a distinct fix within ``0.75 dt`` of every grid instant: across a dropout, or
    positions held while no new fix came, the distance is an interpolation, not a
    measurement (and a standstill with held positions has no noise to weigh against lag).

    Parameters
    ----------
    s_grid : numpy.ndarray
        Along-track distance on the grid [m].
    grid : numpy.ndarray
        Grid instants, step ``dt`` [s].
    dt : float
        Grid step [s].
    time_s : numpy.ndarray
        The trace's sample times [s].
    speed : numpy.ndarray
        The reference speed at ``time_s``, finite and >= 0 [m/s].
    t_fix : numpy.ndarray
        Instants of the distinct fixes, lag removed [s].
    label : str
        The channel's name, for error messages.

    Returns
    -------
    int
        The chosen queue size [-].
    """
    from .noise import reference_queue_size

    m = grid.size
    top = max(1, min(_MAX_REFERENCE_QUEUE, m - 2))
    ref = np.interp(grid, time_s, speed)
    pos = np.clip(np.searchsorted(t_fix, grid), 1, t_fix.size - 1)
    nearest = np.minimum(np.abs(grid - t_fix[pos - 1]), np.abs(t_fix[pos] - grid))
    measured = (nearest <= 0.75 * dt) & (grid >= time_s[0] - 1e-9) & (grid <= time_s[-1] + 1e-9)
    back, ahead = top + 2, 2
    bad = np.r_[0, np.cumsum(~measured)]
    lo = np.clip(np.arange(m) - back, 0, m)
    hi = np.clip(np.arange(m) + ahead + 1, 0, m)
    epochs = (bad[hi] - bad[lo]) == 0
    if not epochs[top:].any():
        raise ValueError(
            f"q_reference {label!r}: no stretch of {back + ahead + 1} grid steps with a distinct "
            f"fix within 0.75 dt of every instant (dropouts, held positions, or fixes sparser "
            f"than the {dt:g} s step) to compare the queues on"
        )
    try:
        Q, _ = reference_queue_size(s_grid, dt, ref, qs=range(1, top + 1), epochs=epochs)
    except ValueError as exc:
        raise ValueError(
            f"q_reference {label!r}: the queue cannot be chosen against this channel ({exc})"
        ) from None
    return int(Q)


def gnss_kinematics(
    trace: Trace,
    *,
    Q: int | None = None,
    acceleration_Q=None,
    gnss_lag_s: float = 0.0,
    repair_glitches: bool | None = None,
    glitch_threshold: float = 3.0,
    grade_window_m: float = 100.0,
    target_velocity_variance: float = 1.0,
    target_acceleration_variance: float | None = None,
    q_reference: str | None = None,
) -> GnssKinematics:
    """Speed, acceleration and grade from positions, elevation and time only.

    Only ``time_s``, ``lat_deg``, ``lon_deg`` and ``elevation_m`` of the trace are read (and
    the ``q_reference`` channel, when named, for the choice of ``Q`` only).

    Parameters
    ----------
    trace : Trace
        The trip.
    Q : int, optional
        Velocity queue size; by default :func:`energy_model.noise.auto_queue_size` on the
        along-track distance with ``target_velocity_variance`` [-], or the reference choice
        when ``q_reference`` is given.
    acceleration_Q : int or sequence of (float, int), optional
        Acceleration queue size (>= 2); by default ``max(Q, 2)`` [-]. A sequence
        ``((v1, Qa1), (v2, Qa2), ..., (inf, Qak))`` selects the queue per sample by the
        estimated speed: ``Qa1`` below ``v1`` [m/s], ``Qa2`` from ``v1`` to ``v2``, and so on.
    gnss_lag_s : float
        Latency of the positions: fix ``k`` is placed at ``time_s[k] - gnss_lag_s`` [s].
    repair_glitches : bool, optional
        Apply the timing-glitch filter (module docstring, step 5). Default: on for traces
        logged at 1 s steps or slower (where fix instants jitter inside their log bins), off
        for faster sampling, whose increments are dominated by white noise: there the
        5-sample Hampel test flags ordinary noise (6 % of the increments at 5 Hz and 0.5 m),
        and replacing one increment of a white error by the local median turns it into a
        lasting offset (acceleration noise five times the white prediction).
    glitch_threshold : float
        Hampel threshold in scaled MADs [-] (> 0).
    grade_window_m : float
        Elevation smoothing length along the path [m].
    target_velocity_variance : float
        Target of the automatic queue choice [(m/s)^2].
    target_acceleration_variance : float, optional
        With ``acceleration_Q`` omitted: choose the smallest acceleration queue whose
        predicted variance under the estimated noise (white + random walk from cubic local
        fits, see :func:`_acceleration_sigma`) is at most this, searched up to 30 s (the
        least-variance queue when none reaches it) [(m/s^2)^2]. Omitted: ``max(Q, 2)``
        (:func:`estimate_trip_energy` sets it from the vehicle, see
        :func:`acceleration_variance_target`).
    q_reference : str, optional
        Name of a channel of the trace holding an independent speed over ground (e.g.
        ``"speed_mps"``: a receiver's Doppler speed from NMEA RMC, a GPX or on-board
        speed) [m/s]. With ``Q`` omitted, ``Q`` is the queue whose speed is closest (RMS, at
        the queue centre) to this channel, ``argmin_Q mean_i (s_Q,i - r~_Q,i)^2``
        (:func:`energy_model.noise.reference_queue_size` on the along-track distance grid
        after lag shift and glitch repair, the channel interpolated from ``trace.time_s`` to
        the grid instants; candidates ``1 .. min(20, m - 2)``, see :func:`_reference_q`).
        Unbiased for the MSE-optimal queue when the channel's error is independent of the
        position errors. Default None: the noise-only choice, as before.

    Returns
    -------
    GnssKinematics
        Series at ``trace.time_s``; ``q_rule`` tells which rule gave ``Q``.

    Raises
    ------
    ValueError
        Bad arguments (each named); ``q_reference`` not a channel of the trace (the message
        lists the available ones), a channel with NaN / infinite or negative values, ``Q``
        given together with ``q_reference``, or a trace too short for the reference choice.
    """
    from .acceleration import acceleration_series
    from .noise import auto_queue_size, estimate_position_noise
    from .velocity import velocity_series

    trace = _check_trace(trace)
    Q = _check_queue_arg("Q", Q, 1)
    reference_speed = _check_q_reference(trace, q_reference, Q)
    q_rule = "given" if Q is not None else "noise"
    schedule = None
    if acceleration_Q is not None and not isinstance(acceleration_Q, (int, np.integer)):
        schedule = _check_schedule(acceleration_Q)
        if target_acceleration_variance is not None:
            raise ValueError(
                "give either an acceleration_Q schedule or target_acceleration_variance"
            )
        Qa = None
    else:
        Qa = _check_queue_arg("acceleration_Q", acceleration_Q, 2)
    lag = float(gnss_lag_s)
    if not np.isfinite(lag) or abs(lag) > 10:
        raise ValueError(f"gnss_lag_s must be finite and within +-10 s, got {gnss_lag_s!r}")
    thr = float(glitch_threshold)
    if not np.isfinite(thr) or thr <= 0:
        raise ValueError(f"glitch_threshold must be positive, got {glitch_threshold!r}")
    t = trace.time_s
    n = len(trace)
    dt = _nominal_step(t)
    idx = _distinct_fixes(trace)
    zeros = np.zeros(n)
    nan = float("nan")
    if idx.size < 3:
        # Never moved (or too few fixes to difference): standing still all along.
        return GnssKinematics(
            t, zeros, zeros, zeros.copy(), zeros.copy(), Q or 1, Qa or 2, nan, nan, nan,
            int(idx.size), 0, "given" if Q is not None else "none",
        )  # fmt: skip
    span = _secant_span(trace, idx, dt)
    s_fix = _fix_distances(trace, idx, span)
    t_fix = t[idx] - lag
    m = int(np.floor((t_fix[-1] - t_fix[0]) / dt)) + 1
    grid = t_fix[0] + dt * np.arange(m)
    if m < 4:
        raise ValueError(f"trace spans too short a time ({t_fix[-1] - t_fix[0]:.3g} s) to estimate")
    s_grid = np.interp(grid, t_fix, s_fix)
    n_glitch = 0
    if repair_glitches is None:
        repair_glitches = dt >= 1.0 - 1e-6
    if repair_glitches:
        u, n_glitch = _hampel_increments(np.diff(s_grid), thr)
        s_grid = np.r_[0.0, np.cumsum(u)]
    noise = estimate_position_noise(s_grid, dt, max_window=min(12, m - 1))
    if Q is None and reference_speed is not None:
        Q = _reference_q(s_grid, grid, dt, t, reference_speed, t_fix, q_reference)
        q_rule = "reference"
    elif Q is None:
        Q, _ = auto_queue_size(s_grid, dt, target_velocity_variance, max_window=min(12, m - 1))
    Q = min(Q, m - 1)
    if Qa is None and target_acceleration_variance is not None:
        target_a = float(target_acceleration_variance)
        if not np.isfinite(target_a) or target_a <= 0:
            raise ValueError(
                "target_acceleration_variance must be positive, got "
                f"{target_acceleration_variance!r}"
            )
        # Noise from cubic local fits: straight-line fits over 12 s of a 1 Hz car trace read
        # the vehicle's own acceleration as about 1 m of noise (cubic: 0.1-0.2 m), which
        # would make the queue needlessly long; on white noise both agree.
        try:
            noise_a = estimate_position_noise(s_grid, dt, max_window=min(12, m - 1), degree=3)
        except ValueError:
            noise_a = noise
        Qa = _queue_for_acceleration_variance(noise_a, dt, target_a, m)
    Qa = max(Q, 2) if Qa is None else Qa
    v = velocity_series(s_grid, dt, Q)
    # Refer each full-queue estimate (samples i >= q) to its queue centre t_i - q dt/2, then
    # sample at the trace times. The head samples i < q (shorter queues, far larger variance:
    # the second difference at 5 Hz and 0.5 m noise has a 30 m/s^2 std) are not used. Between
    # the first and last fix, times before the first centre take the first estimate and times
    # after the last centre the last one (the estimates nearest in time: a trip that ends at
    # constant speed keeps that speed to its last sample). Outside the span of the fixes the
    # vehicle stands (held position before the first / after the last fix). When held rows
    # follow the last fix, the vehicle came to rest there: its speed falls linearly from the
    # last estimate to 0 at the last fix.
    inside = (t >= t_fix[0] - 1e-9) & (t <= t_fix[-1] + 1e-9)
    stops_at_end = idx[-1] < n - 1

    def at_trace(series, q):
        centres = grid[q:] - q * dt / 2.0
        vals = series[q:]
        out = np.where(inside, np.interp(t, centres, vals, left=vals[0], right=vals[-1]), 0.0)
        return out, centres[-1], vals[-1]

    speed, c_last, v_last = at_trace(v, Q)
    if stops_at_end and t_fix[-1] > c_last:
        tail = (t > c_last) & inside
        speed[tail] = v_last * (t_fix[-1] - t[tail]) / (t_fix[-1] - c_last)
    speed = np.maximum(speed, 0.0)

    def acc_at_trace(q):
        q = min(q, m - 1)
        a = at_trace(acceleration_series(s_grid, dt, q), q)[0]
        if stops_at_end:
            a[t >= t_fix[-1] - 1e-9] = 0.0  # at rest at the last fix
        return a

    if schedule is None:
        Qa = min(Qa, m - 1)
        acc = acc_at_trace(Qa)
    else:
        # Speed-banded queue: timing jitter of the fixes makes the along-track error grow
        # with speed, so faster samples take a longer acceleration queue.
        acc = np.zeros(n)
        lower = -np.inf
        for upper, q in schedule:
            band = (speed >= lower) & (speed < upper)
            if band.any():
                acc[band] = acc_at_trace(q)[band]
            lower = upper
        Qa = min(max(q for _, q in schedule), m - 1)
    # Projected steps may be slightly negative (noise); distance for the grade is monotone.
    dist = np.maximum.accumulate(np.interp(t, grid, s_grid))
    slope = _grade(trace, dist, grade_window_m)
    sigma_v = float(np.sqrt(noise.velocity_variance(Q)))
    # Acceleration noise: white part only. Over the short windows of a 1 Hz car trace the
    # estimator's random-walk part cannot be told apart from the vehicle's own changes of
    # acceleration, and counting it as noise over-corrects Km*F^2 by kilowatts.
    sigma_a = _acceleration_sigma(noise, Qa, dt, white_only=True)
    return GnssKinematics(
        time_s=t,
        distance_m=dist,
        speed_mps=speed,
        acceleration_mps2=acc,
        slope_rad=slope,
        Q=int(Q),
        acceleration_Q=int(Qa),
        noise_sigma_m=float(noise.sigma_white_m),
        sigma_v_mps=sigma_v,
        sigma_a_mps2=sigma_a,
        n_fixes=int(idx.size),
        n_glitches=n_glitch,
        q_rule=q_rule,
    )


# Longest automatic acceleration queue [s]: beyond this the estimate averages over whole
# manoeuvres.
_MAX_ACCELERATION_WINDOW_S = 30.0


def _queue_for_acceleration_variance(noise, dt: float, target: float, m: int) -> int:
    """Smallest acceleration queue whose predicted variance is at most ``target``.

    The variance (white + random walk, :func:`_acceleration_sigma`) falls with the queue
    for white noise but rises again for a random walk; the queue is searched from 2 up to
    ``min(m - 1, 30 s / dt)`` samples and, when no queue reaches the target, the one of least
    predicted variance is taken [-].
    """
    top = max(2, min(m - 1, int(np.ceil(_MAX_ACCELERATION_WINDOW_S / dt))))
    best, best_var = 2, np.inf
    for q in range(2, top + 1):
        var = _acceleration_sigma(noise, q, dt) ** 2
        if var <= target:
            return q
        if var < best_var:
            best, best_var = q, var
    return best


def acceleration_variance_target(
    vehicle, speed_mps: float, rel_bias: float = 0.01, terrain: str | None = None
) -> float:
    """Acceleration-error variance whose power bias stays below ``rel_bias`` of cruise power.

    An acceleration error ``e`` (std ``sigma_a``) adds ``M e`` to the drive force,
    ``M = k_r m / eta``, and ``M v e`` plus ``Km (M e)^2`` to the electrical power. The square
    biases the power by ``A sigma_a^2``, ``A = Km M^2``; the regeneration split
    (``regen_efficiency < 1`` on negative power) does not let the linear part cancel either:
    at worst (mean power near zero) it biases by ``B sigma_a``,
    ``B = (1 - regen_efficiency) M v / sqrt(2 pi)`` (the mean of ``max(-x, 0)`` for
    ``x ~ N(0, s^2)`` is ``s / sqrt(2 pi)``). The target is the ``sigma_a^2`` solving
    ``A sigma_a^2 + B sigma_a = rel_bias * P_battery(v)`` at steady speed ``v``.

    Parameters
    ----------
    vehicle : Vehicle or dict
        The vehicle.
    speed_mps : float
        Typical speed of the trip [m/s] (> 0).
    rel_bias : float
        Admitted bias as a fraction of the steady battery power [-] (> 0).
    terrain : str, optional
        Terrain label of ``Kt`` (may be omitted for a vehicle with one).

    Returns
    -------
    float
        Target variance of the acceleration estimate [(m/s^2)^2].
    """
    model = parse_vehicle(vehicle)
    v = float(speed_mps)
    if not np.isfinite(v) or v <= 0:
        raise ValueError(f"speed_mps must be positive [m/s], got {speed_mps!r}")
    eps = float(rel_bias)
    if not np.isfinite(eps) or eps <= 0:
        raise ValueError(f"rel_bias must be positive, got {rel_bias!r}")
    M = model.rotating_mass_factor * model.mass_kg / model.drivetrain_efficiency
    A = model.Km * M * M
    B = max(0.0, 1.0 - model.regen_efficiency) * M * v / np.sqrt(2.0 * np.pi)
    budget = eps * abs(float(battery_power(model, v, terrain=terrain)))
    if A > 0:
        sigma = (-B + np.sqrt(B * B + 4.0 * A * budget)) / (2.0 * A)
    elif B > 0:
        sigma = budget / B
    else:
        return float("inf")
    return float(max(sigma, 1e-6) ** 2)


def _acceleration_sigma(noise, Qa: int, dt: float, white_only: bool = False) -> float:
    """Predicted std of the acceleration estimate under the white + random-walk noise model.

    ``Var[ah] = (sigma_w^2 w^T w + q dt sum_k S_k^2) / dt^4``, ``S_k`` the tail sums of the
    weights ``w`` (as for the velocity in :mod:`energy_model.noise`) [m/s^2].
    """
    from .acceleration import acceleration_weights

    w = acceleration_weights(Qa)
    tails = np.cumsum(w[::-1])[::-1]
    var = noise.sigma_white_m**2 * float(w @ w)
    if not white_only:
        var += noise.random_walk_m2ps * dt * float(tails @ tails)
    return float(np.sqrt(var) / (dt * dt))


def can_kinematics(trace: Trace, *, grade_window_m: float = 100.0) -> GnssKinematics:
    """Kinematics from the trace's on-board speed channel ``speed_mps`` (reference role).

    Acceleration is the central difference of speed over time (``numpy.gradient``); distance
    the running integral of speed (each sample's speed held for its step); grade from the
    elevation over that distance.
    """
    trace = _check_trace(trace)
    if "speed_mps" not in trace.channels:
        raise ValueError("method 'can_speed' needs a 'speed_mps' channel in the trace")
    v = np.asarray(trace.channels["speed_mps"], dtype=float)
    if not np.all(np.isfinite(v)) or np.any(v < 0):
        raise ValueError("channel 'speed_mps' must be finite and non-negative")
    t = trace.time_s
    steps = sample_intervals(t)
    a = np.gradient(v, t)
    dist = np.cumsum(v * steps) - 0.5 * v * steps
    slope = _grade(trace, dist, grade_window_m)
    nan = float("nan")
    return GnssKinematics(t, dist, v, a, slope, 0, 0, nan, nan, nan, 0, 0, "none")


def sample_intervals(time_s) -> np.ndarray:
    """The interval each sample stands for: ``dt_i = t_{i+1} - t_i``, the last one the nominal
    (median) step [s].

    A trace of ``n`` samples covers ``[t_0, t_end]``, ``t_end = t_{n-1} + dt_nominal``: each
    row holds for its interval, as a logger's row does for the bin it averages (MOTIVES
    power and speed are 1 s bin means, and the data set's energy is ``sum P_i * 1 s``). The
    trip energy is the integral of the per-sample power over ``[t_0, t_end]``,
    ``E = sum_i P_i dt_i``, its duration ``sum_i dt_i = t_end - t_0``, and the average power
    ``E / (t_end - t_0)``. Used for the estimated and the measured energy alike.
    """
    t = np.asarray(time_s, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise ValueError("time_s must be a 1-D array of at least 2 times [s]")
    return np.r_[np.diff(t), _nominal_step(t)]


_steps = sample_intervals


def estimate_trip_energy(
    trace: Trace,
    vehicle,
    *,
    method: str = "proposed",
    Q: int | None = None,
    acceleration_Q=None,
    gnss_lag_s: float = 0.0,
    repair_glitches: bool | None = None,
    glitch_threshold: float = 3.0,
    grade_window_m: float = 100.0,
    target_velocity_variance: float = 1.0,
    target_acceleration_variance: float | None = None,
    q_reference: str | None = None,
    speed_scale: float = 1.0,
    terrain: str | None = None,
    payload_kg: float = 0.0,
) -> TripEstimate:
    """Trip energy [Wh] and average power [W] from GNSS alone and a calibrated vehicle.

    ``E = sum_i P_battery(v_i, a_i, theta_i) dt_i / 3600`` (extended model, see
    :mod:`energy_model.power`; ``dt_i`` from :func:`sample_intervals`, so ``E`` is the
    integral over ``[t_0, t_{n-1} + dt_nominal]``, ``duration_s`` that interval's length and
    ``average_power_w = E / duration_s``).

    Acceleration noise does not average out of the energy: it enters ``Km F^2`` squared,
    and regeneration (``regen_efficiency < 1``) recovers less of the negative excursions
    than the positive ones cost. With neither ``acceleration_Q`` nor
    ``target_acceleration_variance`` given (and a method from positions other than
    ``two_point``), the acceleration queue is chosen so that this bias stays below 1 % of
    the vehicle's steady power at the trip's mean speed
    (:func:`acceleration_variance_target`); the MOTIVES preset instead gives its
    cross-validated queues. A 2 t vehicle at 5 m/s with 0.5 m white position noise at 5 Hz
    came out at 24 kW with ``max(Q, 2)``; 2.09 kW with the default (true 2.10 kW).

    Parameters
    ----------
    trace : Trace
        The trip; only time, latitude, longitude and elevation are used, except for
        ``method="can_speed"``, which uses the ``speed_mps`` channel instead of positions.
    vehicle : Vehicle or dict
        Calibrated vehicle (:class:`energy_model.vehicle.Vehicle` or its JSON fields).
    method : str
        ``"proposed"`` (optimal weights, queue ``Q``), ``"two_point"`` (``Q = 1``, the thesis
        baseline, second difference for acceleration), ``"unbiased"`` (proposed plus the
        Hermite bias correction of the speed terms with the estimated speed noise, method.md
        section 2; the noise std is taken proportional to speed, as timing jitter of the
        fixes makes it) or ``"can_speed"``.
    Q : int, optional
        Velocity queue size; automatic (noise estimate, Algorithm 1) when omitted, or chosen
        against the speed channel ``q_reference``.
    q_reference : str, optional
        Speed channel of the trace against which ``Q`` is chosen (methods ``proposed`` and
        ``unbiased``), as in :func:`gnss_kinematics`; default None: the noise-only choice.
        ``two_point`` (``Q = 1``) and ``can_speed`` (no queue) reject it.
    acceleration_Q, target_acceleration_variance
        As in :func:`gnss_kinematics`; when both are omitted the variance target comes from
        the vehicle (above).
    gnss_lag_s, repair_glitches, glitch_threshold, grade_window_m, target_velocity_variance
        As in :func:`gnss_kinematics`.
    speed_scale : float
        Factor mapping GNSS speeds onto the vehicle calibration's speed scale
        (:func:`rescale_kinematics`; the calibration's ``gnss_speed_scale``); 1 keeps them.
        Not applied to ``method="can_speed"`` [-].
    terrain : str, optional
        Terrain label selecting the vehicle's ``Kt``; may be omitted for a vehicle with one.
    payload_kg : float
        Payload carried [kg].

    Returns
    -------
    TripEstimate
        ``q_rule`` tells which rule gave ``Q`` (:data:`Q_RULES`).
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}; got {method!r}")
    model = parse_vehicle(vehicle)
    terrain = model.single_terrain(terrain)
    trace = _check_trace(trace)
    if q_reference is not None and method in ("two_point", "can_speed"):
        raise ValueError(
            f"q_reference chooses the velocity queue; method {method!r} has "
            f"{'Q = 1' if method == 'two_point' else 'no queue'}: got q_reference="
            f"{q_reference!r}"
        )
    if method == "can_speed":
        if speed_scale != 1.0:
            raise ValueError(
                f"speed_scale maps GNSS speeds; method 'can_speed' has none: got {speed_scale!r}"
            )
        kin = can_kinematics(trace, grade_window_m=grade_window_m)
    else:
        if method == "two_point":
            if Q not in (None, 1):
                raise ValueError(f"method 'two_point' uses Q = 1; got Q={Q!r}")
            Q, acceleration_Q = 1, 2
        elif acceleration_Q is None and target_acceleration_variance is None:
            # Generic default: the acceleration queue bounds the power bias of the
            # acceleration noise at 1 % of the steady power at the trip's mean speed.
            span = float(trace.time_s[-1] - trace.time_s[0])
            dist = gnss_distance_m(trace)
            if span > 0 and dist > 0:
                target_acceleration_variance = acceleration_variance_target(
                    model, dist / span, terrain=terrain
                )
        kin = gnss_kinematics(
            trace,
            Q=Q,
            acceleration_Q=acceleration_Q,
            gnss_lag_s=gnss_lag_s,
            repair_glitches=repair_glitches,
            glitch_threshold=glitch_threshold,
            grade_window_m=grade_window_m,
            target_velocity_variance=target_velocity_variance,
            target_acceleration_variance=target_acceleration_variance,
            q_reference=q_reference,
        )
        kin = rescale_kinematics(kin, speed_scale)
    return energy_from_kinematics(kin, model, method, terrain=terrain, payload_kg=payload_kg)


def energy_from_kinematics(
    kin: GnssKinematics,
    vehicle,
    method: str = "proposed",
    *,
    terrain: str | None = None,
    payload_kg: float = 0.0,
) -> TripEstimate:
    """Trip energy from precomputed kinematics (the last step of :func:`estimate_trip_energy`).

    Parameters
    ----------
    kin : GnssKinematics
        From :func:`gnss_kinematics` or :func:`can_kinematics`.
    vehicle : Vehicle or dict
        Calibrated vehicle.
    method : str
        ``"unbiased"`` applies the noise correction; any other name (recorded in the result)
        evaluates the model as it is.
    terrain : str, optional
        Terrain label of ``Kt``; may be omitted for a vehicle with one.
    payload_kg : float
        Payload carried [kg].
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}; got {method!r}")
    model = parse_vehicle(vehicle)
    if method == "unbiased" and np.isfinite(kin.sigma_v_mps):
        # Timing jitter makes the along-track error proportional to speed: the pooled
        # variance sigma^2 is spread as sigma^2 * v^2 / mean(v^2) (zero when standing).
        v = kin.speed_mps
        ms = float(np.mean(v * v))
        scale = v / np.sqrt(ms) if ms > 0 else np.zeros_like(v)
        # Only the speed term is corrected. The acceleration term (Km*(k_r m sigma_a/eta)^2,
        # available in unbiased_battery_power) is not applied: on 1 Hz vehicle traces the noise
        # estimate cannot tell noise from the vehicle's own changes of acceleration (it reports
        # about 1 m of white noise on a noise-free simulated trip), and the over-correction of
        # Km*F^2 then reaches kilowatts.
        power = unbiased_battery_power(
            model,
            v,
            kin.sigma_v_mps * scale,
            kin.acceleration_mps2,
            kin.slope_rad,
            payload_kg=payload_kg,
            terrain=terrain,
        )
    else:
        power = battery_power(
            model,
            kin.speed_mps,
            kin.acceleration_mps2,
            kin.slope_rad,
            payload_kg=payload_kg,
            terrain=terrain,
        )
    power = np.asarray(power, dtype=float)
    steps = sample_intervals(kin.time_s)
    duration = float(steps.sum())
    energy_wh = float(np.dot(power, steps) / 3600.0)
    if not np.isfinite(energy_wh):
        raise ValueError("trip energy is not finite; check the trace and vehicle values")
    return TripEstimate(
        energy_wh=energy_wh,
        average_power_w=energy_wh * 3600.0 / duration,
        time_s=kin.time_s,
        speed_mps=kin.speed_mps,
        power_w=power,
        distance_m=float(kin.distance_m[-1]),
        Q=int(kin.Q),
        noise_sigma_m=float(kin.noise_sigma_m),
        method=method,
        duration_s=duration,
        acceleration_mps2=kin.acceleration_mps2,
        slope_rad=kin.slope_rad,
        q_rule=str(kin.q_rule),
    )
