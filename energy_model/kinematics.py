"""GNSS kinematics: speed, acceleration and grade of a trip from positions, elevation and time.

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

Stages
------
:func:`gnss_kinematics` runs three stages; each result is reusable by the next, so a trace
is projected to local coordinates once however many settings are tried on it:

* :func:`project_trace` -> :class:`LocalTrack`: steps 1 and 3 (the distinct fixes in local
  East-North-Up); :func:`gnss_distance_m` takes it too;
* :func:`along_track` -> :class:`AlongTrack`: steps 2-5 (the along-track distance on the
  grid) and the white-noise estimate of that distance;
* :func:`velocity_queue` (the choice of ``Q`` alone) and :func:`along_track_kinematics`
  -> :class:`GnssKinematics`: steps 6 and 7.

:func:`can_kinematics` gives the same result type from an on-board speed channel and
:func:`rescale_kinematics` maps kinematics onto another speed scale.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from . import budget
from .gnss import geodetic_to_enu
from .grade import grade_from_elevation
from .trace import Trace

if TYPE_CHECKING:
    from .noise import PositionNoise

__all__ = [
    "MIN_GRID_SAMPLES",
    "Q_RULES",
    "GnssKinematics",
    "LocalTrack",
    "AlongTrack",
    "check_trace",
    "project_trace",
    "along_track",
    "velocity_queue",
    "along_track_kinematics",
    "gnss_kinematics",
    "can_kinematics",
    "rescale_kinematics",
    "gnss_distance_m",
    "acceleration_sigma",
]

#: How the velocity queue ``Q`` of a result was chosen (``GnssKinematics.q_rule``).
Q_RULES = ("given", "noise", "reference", "none")

#: Fewest samples on a moving trace's regular time grid: the white-noise estimate
#: (:func:`energy_model.noise.estimate_position_noise`, degree 1) needs three windows of 4.
MIN_GRID_SAMPLES = 12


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


@dataclass(frozen=True, eq=False)
class LocalTrack:
    """The distinct fixes of a trace in the local East-North-Up plane (steps 1 and 3).

    Made by :func:`project_trace`, once per trace; the direction of motion, the along-track
    distance (:func:`along_track`) and the path length (:func:`gnss_distance_m`) are
    computed from it.

    Parameters
    ----------
    trace : Trace
        The trace.
    fix_index : numpy.ndarray
        Rows of the trace whose (lat, lon) differ from the previous row's, the first row
        included [-].
    east_m, north_m : numpy.ndarray
        East and north of those fixes, origin at the first one
        (:func:`energy_model.gnss.geodetic_to_enu`, height 0) [m].
    """

    trace: Trace
    fix_index: np.ndarray
    east_m: np.ndarray
    north_m: np.ndarray

    @property
    def n_fixes(self) -> int:
        """Number of distinct fixes [-]."""
        return int(self.fix_index.size)


@dataclass(frozen=True, eq=False)
class AlongTrack:
    """Along-track distance of a trace on a regular time grid, and its noise (steps 2-5).

    Made by :func:`along_track`; :func:`velocity_queue` and :func:`along_track_kinematics`
    take it.

    Parameters
    ----------
    track : LocalTrack
        The projected trace.
    time_step_s : float
        Nominal (median) step of the trace, the grid step [s].
    gnss_lag_s : float
        Latency removed from the fix times [s].
    fix_time_s : numpy.ndarray
        Instants of the distinct fixes, ``time_s[fix_index] - gnss_lag_s`` [s].
    grid_time_s : numpy.ndarray
        Grid instants from the first fix instant, step ``time_step_s`` [s] (empty when the
        trace never moved: fewer than 3 distinct fixes).
    distance_m : numpy.ndarray
        Along-track distance at the grid instants, after the timing-glitch repair [m]
        (empty when the trace never moved).
    secant_span : int
        Half-width of the secant giving the direction of motion, 0 for plain chords [-].
    n_glitches : int
        Increments replaced by the timing-glitch filter [-].
    noise : energy_model.noise.PositionNoise or None
        Noise of ``distance_m`` from straight-line local fits over up to 12 samples
        (:func:`energy_model.noise.estimate_position_noise`); None when the trace never
        moved.
    """

    track: LocalTrack
    time_step_s: float
    gnss_lag_s: float
    fix_time_s: np.ndarray
    grid_time_s: np.ndarray
    distance_m: np.ndarray
    secant_span: int
    n_glitches: int
    noise: PositionNoise | None

    @property
    def moving(self) -> bool:
        """True when the trace has at least 3 distinct fixes to difference."""
        return self.track.n_fixes >= 3


def check_trace(trace) -> Trace:
    """The trace of a kinematics estimate, checked: a :class:`Trace` of at least 3 samples.

    Raises
    ------
    ValueError
        Not a :class:`energy_model.trace.Trace`, or fewer than 3 samples.
    """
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


def project_trace(trace: Trace) -> LocalTrack:
    """The distinct fixes of a trace in local East-North-Up (module docstring, steps 1 and 3).

    The one projection of the pipeline: every later stage (:func:`along_track`,
    :func:`gnss_kinematics`, :func:`gnss_distance_m`) accepts the result, so a trace that is
    estimated several times (other queues, the path length for the acceleration target) is
    projected once.

    Parameters
    ----------
    trace : Trace
        The trip (at least 3 samples); only ``lat_deg`` and ``lon_deg`` are projected.

    Returns
    -------
    LocalTrack
        Fix rows and their east / north, origin at the first fix [m].
    """
    trace = check_trace(trace)
    idx = _distinct_fixes(trace)
    east, north, _ = geodetic_to_enu(trace.lat_deg[idx], trace.lon_deg[idx])
    return LocalTrack(trace=trace, fix_index=idx, east_m=east, north_m=north)


def _as_track(trace) -> LocalTrack:
    return trace if isinstance(trace, LocalTrack) else project_trace(trace)


def _fix_distances(track: LocalTrack, span: int = 0) -> np.ndarray:
    """Cumulative along-track distance of the distinct fixes [m].

    ``span = 0``: chord lengths ``|r_{k+1} - r_k|``. ``span = h >= 1``: each step projected on
    the direction of the wider secant ``r_{k+1+h} - r_{k-h}`` (indices clipped to the trace),
    ``ds_k = (r_{k+1} - r_k) . u_k``. A chord's length is biased upwards by the noise across
    the track (``E|d + e| ~ d + sigma_c^2 / d`` per step, 28 % at 1 m steps and 0.5 m
    noise); the projection has that noise in first order only (zero mean), and the
    direction error ``phi`` of a secant of length ``L`` costs ``phi^2/2 ~ sigma^2/L^2``.
    """
    east, north = track.east_m, track.north_m
    n = track.n_fixes
    de, dn = np.diff(east), np.diff(north)
    if span <= 0 or n < 3:
        return np.r_[0.0, np.cumsum(np.hypot(de, dn))]
    k = np.arange(n - 1)
    hi = np.minimum(k + 1 + span, n - 1)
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


def _secant_span(track: LocalTrack, dt: float) -> int:
    """Half-width ``h`` of the secant giving the direction of motion (see :func:`_fix_distances`).

    0 (plain chords) when the median moving chord is at least ``_SECANT_OVER_NOISE`` times
    the white noise of the planar fixes (:func:`energy_model.noise.estimate_position_noise`,
    quadratic local fits, east and north pooled); otherwise the smallest ``h`` whose median
    secant over ``2h + 1`` steps is that long (at most ``_MAX_SECANT_SPAN``).
    """
    from .noise import estimate_position_noise

    n = track.n_fixes
    if n < 15:
        return 0
    east, north = track.east_m, track.north_m
    xy = np.column_stack([east, north])
    try:
        sigma = estimate_position_noise(xy, dt, max_window=min(12, n // 3), degree=2)
    except ValueError:
        return 0
    need = _SECANT_OVER_NOISE * sigma.sigma_white_m
    chords = np.hypot(np.diff(east), np.diff(north))
    moving = chords > 0
    if not moving.any() or np.median(chords[moving]) >= need:
        return 0
    for h in range(1, _MAX_SECANT_SPAN + 1):
        if 2 * h + 2 > n:
            return h - 1
        sec = np.hypot(
            east[2 * h + 1 :] - east[: -2 * h - 1], north[2 * h + 1 :] - north[: -2 * h - 1]
        )
        sec = sec[sec > 0]
        if sec.size and np.median(sec) >= need:
            return h
    return _MAX_SECANT_SPAN


def gnss_distance_m(trace) -> float:
    """Path length of a trace: sum of chords between successive distinct fixes [m].

    Parameters
    ----------
    trace : Trace or LocalTrack
        The trace, or its projection (:func:`project_trace`).
    """
    track = _as_track(trace)
    if track.n_fixes < 2:
        return 0.0
    return float(_fix_distances(track)[-1])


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


# Largest candidate queue of the reference choice (as energy_model.studies.gsdc's check) [-].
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


def _check_lag(gnss_lag_s) -> float:
    lag = float(gnss_lag_s)
    if not np.isfinite(lag) or abs(lag) > 10:
        raise ValueError(f"gnss_lag_s must be finite and within +-10 s, got {gnss_lag_s!r}")
    return lag


def _check_glitch_threshold(glitch_threshold) -> float:
    thr = float(glitch_threshold)
    if not np.isfinite(thr) or thr <= 0:
        raise ValueError(f"glitch_threshold must be positive, got {glitch_threshold!r}")
    return thr


def _check_queue_args(trace: Trace, Q, acceleration_Q, target_acceleration_variance, q_reference):
    """``(Q, reference_speed, schedule, Qa)`` checked, as :func:`gnss_kinematics` takes them."""
    Q = _check_queue_arg("Q", Q, 1)
    reference_speed = _check_q_reference(trace, q_reference, Q)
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
    return Q, reference_speed, schedule, Qa


def along_track(
    trace,
    *,
    gnss_lag_s: float = 0.0,
    repair_glitches: bool | None = None,
    glitch_threshold: float = 3.0,
) -> AlongTrack:
    """Along-track distance on the trace's time grid and its noise (module docstring, 2-5).

    Parameters
    ----------
    trace : Trace or LocalTrack
        The trip, or its projection (:func:`project_trace`; a trace is projected here).
    gnss_lag_s, repair_glitches, glitch_threshold
        As in :func:`gnss_kinematics`.

    Returns
    -------
    AlongTrack
        Grid, distance and noise estimate; for a trace that never moved (fewer than 3
        distinct fixes) empty grid and distance and no noise estimate.

    Raises
    ------
    ValueError
        Bad arguments (each named), or fixes spanning fewer than 4 grid steps.
    """
    from .noise import estimate_position_noise

    if not isinstance(trace, LocalTrack):
        trace = check_trace(trace)
    lag = _check_lag(gnss_lag_s)
    thr = _check_glitch_threshold(glitch_threshold)
    track = _as_track(trace)
    t = track.trace.time_s
    dt = _nominal_step(t)
    t_fix = t[track.fix_index] - lag
    if track.n_fixes < 3:
        # Never moved (or too few fixes to difference): nothing to place on a grid.
        empty = np.zeros(0)
        return AlongTrack(track, dt, lag, t_fix, empty, empty.copy(), 0, 0, None)
    span = _secant_span(track, dt)
    s_fix = _fix_distances(track, span)
    m = int(np.floor((t_fix[-1] - t_fix[0]) / dt)) + 1
    grid = t_fix[0] + dt * np.arange(m)
    if m < MIN_GRID_SAMPLES:
        raise ValueError(
            f"trace spans too short a time ({t_fix[-1] - t_fix[0]:.3g} s) to estimate its "
            f"kinematics: its {len(t)} samples give {m} on its regular time grid (step "
            f"{dt:.3g} s), and at least {MIN_GRID_SAMPLES} are needed (the positioning noise "
            "is estimated from them)"
        )
    s_grid = np.interp(grid, t_fix, s_fix)
    n_glitch = 0
    if repair_glitches is None:
        repair_glitches = dt >= 1.0 - 1e-6
    if repair_glitches:
        u, n_glitch = _hampel_increments(np.diff(s_grid), thr)
        s_grid = np.r_[0.0, np.cumsum(u)]
    noise = estimate_position_noise(s_grid, dt, max_window=min(12, m - 1))
    return AlongTrack(
        track=track,
        time_step_s=dt,
        gnss_lag_s=lag,
        fix_time_s=t_fix,
        grid_time_s=grid,
        distance_m=s_grid,
        secant_span=int(span),
        n_glitches=n_glitch,
        noise=noise,
    )


def _velocity_queue(along: AlongTrack, Q, target_velocity_variance, reference_speed, label):
    """``(Q, q_rule)`` of checked arguments (:func:`velocity_queue`)."""
    from .noise import auto_queue_size

    if not along.moving:
        return (Q or 1), ("given" if Q is not None else "none")
    s_grid, dt = along.distance_m, along.time_step_s
    m = s_grid.size
    if Q is not None:
        q_rule = "given"
    elif reference_speed is not None:
        Q = _reference_q(
            s_grid,
            along.grid_time_s,
            dt,
            along.track.trace.time_s,
            reference_speed,
            along.fix_time_s,
            label,
        )
        q_rule = "reference"
    else:
        # along_track made this very estimate (degree 1, the same windows): not again
        window = min(12, m - 1)
        noise = along.noise
        if noise is not None and (noise.max_window, noise.fit_degree, noise.n_samples) != (
            min(window, m // 3), 1, m,
        ):  # fmt: skip
            noise = None  # an AlongTrack made otherwise: estimated here
        Q, _ = auto_queue_size(s_grid, dt, target_velocity_variance, max_window=window, noise=noise)
        q_rule = "noise"
    return min(Q, m - 1), q_rule


def velocity_queue(
    along: AlongTrack,
    *,
    Q: int | None = None,
    target_velocity_variance: float = 1.0,
    q_reference: str | None = None,
) -> tuple[int, str]:
    """The velocity queue :func:`along_track_kinematics` uses, without the series.

    A caller that sets the acceleration queue from the velocity's (as
    :func:`planner.observations.observations_from_trace` does) chooses ``Q`` here and then
    runs the kinematics once with both queues given.

    Parameters
    ----------
    along : AlongTrack
        From :func:`along_track`.
    Q, target_velocity_variance, q_reference
        As in :func:`gnss_kinematics`.

    Returns
    -------
    Q : int
        Queue size, at most the grid length - 1 (``Q`` or 1 for a trace that never moved)
        [-].
    q_rule : str
        How it was chosen (:data:`Q_RULES`).
    """
    Q = _check_queue_arg("Q", Q, 1)
    reference_speed = _check_q_reference(along.track.trace, q_reference, Q)
    return _velocity_queue(along, Q, target_velocity_variance, reference_speed, q_reference)


def along_track_kinematics(
    along: AlongTrack,
    *,
    Q: int | None = None,
    acceleration_Q=None,
    grade_window_m: float = 100.0,
    target_velocity_variance: float = 1.0,
    target_acceleration_variance: float | None = None,
    q_reference: str | None = None,
) -> GnssKinematics:
    """Speed, acceleration and grade from an along-track distance (module docstring, 6-7).

    Parameters
    ----------
    along : AlongTrack
        From :func:`along_track`.
    Q, acceleration_Q, grade_window_m, q_reference
        As in :func:`gnss_kinematics`.
    target_velocity_variance, target_acceleration_variance
        As in :func:`gnss_kinematics`.

    Returns
    -------
    GnssKinematics
        Series at the trace's times; ``q_rule`` tells which rule gave ``Q``.
    """
    from .acceleration import acceleration_series
    from .noise import estimate_position_noise
    from .velocity import velocity_series

    trace = along.track.trace
    Q, reference_speed, schedule, Qa = _check_queue_args(
        trace, Q, acceleration_Q, target_acceleration_variance, q_reference
    )
    t = trace.time_s
    n = len(trace)
    idx = along.track.fix_index
    if not along.moving:
        # Never moved (or too few fixes to difference): standing still all along.
        zeros = np.zeros(n)
        nan = float("nan")
        return GnssKinematics(
            t, zeros, zeros, zeros.copy(), zeros.copy(), Q or 1, Qa or 2, nan, nan, nan,
            int(idx.size), 0, "given" if Q is not None else "none",
        )  # fmt: skip
    Q, q_rule = _velocity_queue(along, Q, target_velocity_variance, reference_speed, q_reference)
    budget.check()  # between the pipeline's stages: a caller's time budget stops it here
    dt = along.time_step_s
    grid, s_grid, t_fix, noise = along.grid_time_s, along.distance_m, along.fix_time_s, along.noise
    m = grid.size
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
    budget.check()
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
    sigma_a = acceleration_sigma(noise, Qa, dt, white_only=True)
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
        n_glitches=along.n_glitches,
        q_rule=q_rule,
    )


def gnss_kinematics(
    trace,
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
    trace : Trace or LocalTrack
        The trip, or its projection (:func:`project_trace`), which the stages reuse: a
        trace is projected here, once (:func:`along_track`, :func:`along_track_kinematics`).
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
        fits, see :func:`acceleration_sigma`) is at most this, searched up to 30 s (the
        least-variance queue when none reaches it) [(m/s^2)^2]. Omitted: ``max(Q, 2)``
        (:func:`energy_model.trip_energy.estimate_trip_energy` sets it from the vehicle, see
        :func:`energy_model.trip_energy.acceleration_variance_target`).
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
    if isinstance(trace, LocalTrack):
        track, trace = trace, trace.trace
    else:
        track, trace = None, check_trace(trace)
    _check_queue_args(trace, Q, acceleration_Q, target_acceleration_variance, q_reference)
    _check_lag(gnss_lag_s)
    _check_glitch_threshold(glitch_threshold)
    along = along_track(
        project_trace(trace) if track is None else track,
        gnss_lag_s=gnss_lag_s,
        repair_glitches=repair_glitches,
        glitch_threshold=glitch_threshold,
    )
    return along_track_kinematics(
        along,
        Q=Q,
        acceleration_Q=acceleration_Q,
        grade_window_m=grade_window_m,
        target_velocity_variance=target_velocity_variance,
        target_acceleration_variance=target_acceleration_variance,
        q_reference=q_reference,
    )


# Longest automatic acceleration queue [s]: beyond this the estimate averages over whole
# manoeuvres.
_MAX_ACCELERATION_WINDOW_S = 30.0


def _queue_for_acceleration_variance(noise, dt: float, target: float, m: int) -> int:
    """Smallest acceleration queue whose predicted variance is at most ``target``.

    The variance (white + random walk, :func:`acceleration_sigma`) falls with the queue
    for white noise but rises again for a random walk; the queue is searched from 2 up to
    ``min(m - 1, 30 s / dt)`` samples and, when no queue reaches the target, the one of least
    predicted variance is taken [-].
    """
    top = max(2, min(m - 1, int(np.ceil(_MAX_ACCELERATION_WINDOW_S / dt))))
    best, best_var = 2, np.inf
    for q in range(2, top + 1):
        var = acceleration_sigma(noise, q, dt) ** 2
        if var <= target:
            return q
        if var < best_var:
            best, best_var = q, var
    return best


def acceleration_sigma(noise, Qa: int, dt: float, white_only: bool = False) -> float:
    """Predicted std of the acceleration estimate under the white + random-walk noise model.

    ``Var[ah] = (sigma_w^2 w^T w + q dt sum_k S_k^2) / dt^4``, ``S_k`` the tail sums of the
    weights ``w`` (as for the velocity in :mod:`energy_model.noise`).

    Parameters
    ----------
    noise : energy_model.noise.PositionNoise
        White std ``sigma_w`` [m] and random-walk intensity ``q`` [m^2/s] of the distance.
    Qa : int
        Acceleration queue size (>= 2) [-].
    dt : float
        Sample step [s].
    white_only : bool
        Leave the random-walk part out.

    Returns
    -------
    float
        Std of the acceleration estimate [m/s^2].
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
    trace = check_trace(trace)
    if "speed_mps" not in trace.channels:
        raise ValueError("method 'can_speed' needs a 'speed_mps' channel in the trace")
    v = np.asarray(trace.channels["speed_mps"], dtype=float)
    if not np.all(np.isfinite(v)) or np.any(v < 0):
        raise ValueError("channel 'speed_mps' must be finite and non-negative")
    t = trace.time_s
    # each sample holds for the step to the next, the last for the nominal step (the
    # intervals of energy_model.trip_energy.sample_intervals)
    steps = np.r_[np.diff(t), _nominal_step(t)]
    a = np.gradient(v, t)
    dist = np.cumsum(v * steps) - 0.5 * v * steps
    slope = _grade(trace, dist, grade_window_m)
    nan = float("nan")
    return GnssKinematics(t, dist, v, a, slope, 0, 0, nan, nan, nan, 0, 0, "none")
