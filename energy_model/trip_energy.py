"""Trip energy and average power from GNSS alone (latitude, longitude, elevation, time).

Speed, acceleration and grade come from the GNSS kinematics pipeline
(:func:`energy_model.kinematics.gnss_kinematics`: held positions, latency, along-track
distance, gaps, timing glitches, optimal velocity and acceleration filters, grade); the
trace is projected to local coordinates once per estimate
(:func:`energy_model.kinematics.project_trace`).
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

from dataclasses import dataclass

import numpy as np

from .kinematics import (
    GnssKinematics,
    can_kinematics,
    check_trace,
    gnss_distance_m,
    gnss_kinematics,
    project_trace,
    rescale_kinematics,
)
from .power import battery_power, unbiased_battery_power
from .trace import Trace
from .vehicle import parse_vehicle

__all__ = [
    "TripEstimate",
    "METHODS",
    "MOTIVES_SETTINGS",
    "estimate_trip_energy",
    "energy_from_kinematics",
    "acceleration_variance_target",
    "sample_intervals",
]

METHODS = ("proposed", "two_point", "unbiased", "can_speed")

# The settings the 5-fold cross-validation on the MOTIVES road trips chose inside its training
# folds (4 of 5 folds, seed 0; see energy_model.studies.validation): automatic velocity queue,
# acceleration queue banded by speed, no glitch filter, the data set's 0.13 s position lag.
# For 1 Hz binned car logs like MOTIVES; the defaults of estimate_trip_energy stay generic.
MOTIVES_SETTINGS = {
    "Q": None,
    "acceleration_Q": ((8.0, 4), (18.0, 7), (float("inf"), 10)),
    "repair_glitches": False,
    "gnss_lag_s": 0.13,
}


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
        How ``Q`` was chosen, as :attr:`energy_model.kinematics.GnssKinematics.q_rule`
        (:data:`energy_model.kinematics.Q_RULES`).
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
    return np.r_[np.diff(t), float(np.median(np.diff(t)))]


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
        Hermite bias correction of the speed terms with the estimated speed noise,
        :func:`energy_model.power.unbiased_battery_power`; the noise std is taken
        proportional to speed, as timing jitter of the fixes makes it) or ``"can_speed"``.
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
        ``q_rule`` tells which rule gave ``Q`` (:data:`energy_model.kinematics.Q_RULES`).
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}; got {method!r}")
    model = parse_vehicle(vehicle)
    terrain = model.single_terrain(terrain)
    trace = check_trace(trace)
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
        # The one projection of this estimate: path length and kinematics both reuse it.
        track = project_trace(trace)
        if acceleration_Q is None and target_acceleration_variance is None:
            # Generic default: the acceleration queue bounds the power bias of the
            # acceleration noise at 1 % of the steady power at the trip's mean speed.
            span = float(trace.time_s[-1] - trace.time_s[0])
            dist = gnss_distance_m(track)
            if span > 0 and dist > 0:
                target_acceleration_variance = acceleration_variance_target(
                    model, dist / span, terrain=terrain
                )
        kin = gnss_kinematics(
            track,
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
