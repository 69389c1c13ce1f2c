"""Battery power of a vehicle in motion: the one physics behind trip energy, calibration,
observations and the planner's per-edge energy.

The thesis model (Eq. 3.2) holds for steady motion on flat ground. Real driving adds the
inertial force ``m*a``, the grade force ``m*g*sin(theta)``, the payload, regeneration while
braking and the auxiliary load. With every force referred to the battery through the
drivetrain efficiency ``eta`` (as ``Kv`` and ``Kt`` already are, Eq. 2.1-2.5 and 3.2 of
the thesis; :mod:`energy_model.tractive`):

    F = Kv*v^2 + Kt[terrain]*(m/mass_kg)*cos(theta)
        + (m*g*sin(theta) + k_r*m*a) / eta                                   [N]
    P = Km*F^2 + F*v                                                          (Eq. 3.2 form)
    P_battery = P                        where P >= 0
              = regen_efficiency * P     where P < 0     (energy recovered)
    P_battery += auxiliary_power_w

with ``m = mass_kg + payload_kg`` and ``k_r`` the rotating-mass factor. With ``a = 0``,
``theta = 0``, no payload and no auxiliary load, ``F = Kv*v^2 + Kt`` and ``P`` is exactly
Eq. 3.2 (:func:`energy_model.tractive.tractive_power`). The planner's edge energy is
:func:`battery_power` at ``a = 0`` times the edge time (:mod:`planner.energy`).

Every function takes the :class:`~energy_model.vehicle.Vehicle` and a ``terrain``: one label,
an array of labels (one per sample), or None for a vehicle with a single ``Kt``.
"""

from __future__ import annotations

import numpy as np

from .checks import finite_number
from .tractive import GRAVITY_MPS2
from .vehicle import UnknownTerrainError, Vehicle, parse_vehicle

__all__ = [
    "terrain_force",
    "drive_force",
    "electrical_power",
    "battery_power",
    "unbiased_battery_power",
    "battery_from_electrical",
]


def terrain_force(vehicle: Vehicle, terrain=None):
    """Flat-ground ``Kt`` of the unladen vehicle for each terrain label [N].

    Parameters
    ----------
    vehicle : Vehicle
        The vehicle.
    terrain : str, array_like of str, or None
        One label, one label per sample, or None for a vehicle with a single ``Kt``.

    Returns
    -------
    float or numpy.ndarray
        ``Kt`` [N], a float for one label, else an array of the labels' shape.

    Raises
    ------
    UnknownTerrainError
        A label has no ``Kt`` in the vehicle.
    """
    if terrain is None or isinstance(terrain, str):
        return vehicle.kt(terrain)
    labels = np.asarray(terrain)
    if labels.dtype.kind not in "US":
        labels = labels.astype(str)
    forces = np.full(labels.shape, np.nan)
    for name, force in vehicle.Kt.items():
        forces[labels == name] = force
    missing = np.isnan(forces)
    if missing.any():
        raise UnknownTerrainError(str(labels[missing][0]), vehicle.Kt)
    return forces


def _kinematics(speed, acceleration, slope_rad):
    v = np.asarray(speed, dtype=float)
    a = np.asarray(acceleration, dtype=float)
    theta = np.asarray(slope_rad, dtype=float)
    for label, arr in (("speed", v), ("acceleration", a), ("slope_rad", theta)):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{label} contains NaN or infinite values")
    if np.any(np.abs(theta) > np.pi / 2):
        raise ValueError("slope_rad must lie within [-pi/2, pi/2]")
    try:
        v, a, theta = np.broadcast_arrays(v, a, theta)
    except ValueError as exc:
        raise ValueError(
            f"speed, acceleration and slope_rad cannot be broadcast together: {exc}"
        ) from None
    return v, a, theta


def drive_force(vehicle, speed, acceleration=0.0, slope_rad=0.0, payload_kg=0.0, terrain=None):
    """Drive force referred to the battery [N].

    ``F = Kv*v^2 + Kt[terrain]*(m/mass_kg)*cos(theta) + (m*g*sin(theta) + k_r*m*a)/eta``,
    ``m = mass_kg + payload_kg`` (rolling force scales with the normal load).

    Parameters
    ----------
    vehicle : Vehicle or mapping
        The vehicle.
    speed : array_like
        Vehicle speed over ground [m/s].
    acceleration : array_like
        Longitudinal (tangential) acceleration [m/s^2].
    slope_rad : array_like
        Grade angle ``theta``, positive uphill [rad].
    payload_kg : float
        Mass carried in addition to ``mass_kg`` [kg] (>= 0).
    terrain : str, array_like of str, or None
        Terrain label(s) selecting ``Kt`` (see :func:`terrain_force`).

    Returns
    -------
    numpy.ndarray
        Force [N], broadcast shape of the inputs.
    """
    vehicle = parse_vehicle(vehicle)
    v, a, theta = _kinematics(speed, acceleration, slope_rad)
    payload = finite_number("payload_kg", payload_kg, nonnegative=True, upper=1e7)
    kt = terrain_force(vehicle, terrain)
    m = vehicle.mass_kg + payload
    eta = vehicle.drivetrain_efficiency
    return (
        vehicle.Kv * v * v
        + kt * (m / vehicle.mass_kg) * np.cos(theta)
        + (m * GRAVITY_MPS2 * np.sin(theta) + vehicle.rotating_mass_factor * m * a) / eta
    )


def electrical_power(vehicle, speed, acceleration=0.0, slope_rad=0.0, payload_kg=0.0, terrain=None):
    """Electrical drive power before regeneration losses, ``P = Km*F^2 + F*v`` [W].

    Negative where the vehicle brakes or rolls downhill. Equals Eq. 3.2 when
    ``acceleration = slope_rad = payload_kg = 0``. Parameters as :func:`drive_force`.
    """
    vehicle = parse_vehicle(vehicle)
    force = drive_force(vehicle, speed, acceleration, slope_rad, payload_kg, terrain)
    v = np.broadcast_to(np.asarray(speed, dtype=float), force.shape)
    return vehicle.Km * force * force + force * v


def battery_from_electrical(vehicle: Vehicle, power_w):
    """Battery power from electrical drive power [W]: regeneration share, then auxiliaries.

    ``P_battery = P`` where ``P >= 0``, ``regen_efficiency * P`` where ``P < 0``, plus
    ``auxiliary_power_w``.

    Parameters
    ----------
    vehicle : Vehicle
        The vehicle.
    power_w : array_like
        Electrical drive power [W].

    Returns
    -------
    numpy.ndarray or float
        Battery power [W] (float for a scalar).
    """
    p = np.asarray(power_w, dtype=float)
    p = np.where(p < 0, vehicle.regen_efficiency * p, p) + vehicle.auxiliary_power_w
    return p if p.ndim else float(p)


def battery_power(vehicle, speed, acceleration=0.0, slope_rad=0.0, payload_kg=0.0, terrain=None):
    """Battery power of the vehicle [W] (positive = discharge).

    ``P_battery = P`` where ``P >= 0``, ``regen_efficiency*P`` where ``P < 0``, plus
    ``auxiliary_power_w``; ``P = Km*F^2 + F*v`` with ``F`` from :func:`drive_force`.

    Parameters
    ----------
    vehicle : Vehicle or mapping
        The vehicle.
    speed : array_like
        Vehicle speed over ground [m/s].
    acceleration : array_like
        Longitudinal acceleration [m/s^2].
    slope_rad : array_like
        Grade angle, positive uphill [rad].
    payload_kg : float
        Mass carried in addition to ``mass_kg`` [kg].
    terrain : str, array_like of str, or None
        Terrain label(s) selecting ``Kt``.

    Returns
    -------
    numpy.ndarray or float
        Battery power [W], broadcast shape of the inputs (float for scalar input).
    """
    vehicle = parse_vehicle(vehicle)
    p = electrical_power(vehicle, speed, acceleration, slope_rad, payload_kg, terrain)
    return battery_from_electrical(vehicle, p)


def unbiased_battery_power(
    vehicle,
    speed_estimate,
    sigma_v,
    acceleration=0.0,
    slope_rad=0.0,
    *,
    sigma_a=0.0,
    payload_kg=0.0,
    terrain=None,
):
    """Battery power with the speed-noise bias removed (Hermite correction of Eq. 3.3-3.5).

    The bias of Eq. 3.3-3.5 of the thesis (:func:`energy_model.statistics.unbiased_power`)
    removed term by term.

    With ``vh = v + e``, ``e ~ N(0, sigma_v^2)`` and ``K`` the speed-independent part of the
    drive force, ``P = Km*Kv^2*v^4 + Kv*v^3 + 2*Km*Kv*K*v^2 + K*v + Km*K^2``. Each power of
    ``v`` is replaced by its unbiased Hermite form (``v^2 -> vh^2 - s^2``,
    ``v^3 -> vh^3 - 3 s^2 vh``, ``v^4 -> vh^4 - 6 s^2 vh^2 + 3 s^4``), so the electrical
    power is unbiased before the regeneration split and the auxiliary load are applied.
    A noisy acceleration estimate (std ``sigma_a``, independent of the speed error, as the
    first- and second-derivative least-squares estimates at a symmetric queue's centre are)
    inflates ``Km*K^2`` by ``Km*(k_r*m/eta)^2*sigma_a^2``, which is subtracted.

    Parameters
    ----------
    vehicle : Vehicle or mapping
        The vehicle.
    speed_estimate : array_like
        Noisy speed estimate ``vh`` [m/s].
    sigma_v : float or array_like
        Standard deviation of the speed estimate [m/s] (>= 0).
    acceleration, slope_rad : array_like
        As in :func:`battery_power` [m/s^2], [rad].
    sigma_a : float or array_like
        Standard deviation of the acceleration estimate [m/s^2] (>= 0).
    payload_kg : float
        Payload [kg].
    terrain : str, array_like of str, or None
        Terrain label(s) selecting ``Kt``.
    """
    vehicle = parse_vehicle(vehicle)
    s = np.asarray(sigma_v, dtype=float)
    if not np.all(np.isfinite(s)) or np.any(s < 0):
        raise ValueError("sigma_v must be finite and non-negative")
    sa = np.asarray(sigma_a, dtype=float)
    if not np.all(np.isfinite(sa)) or np.any(sa < 0):
        raise ValueError("sigma_a must be finite and non-negative")
    vh = np.asarray(speed_estimate, dtype=float)
    k = drive_force(vehicle, 0.0 * vh, acceleration, slope_rad, payload_kg, terrain)
    vh = np.broadcast_to(vh, k.shape)
    s2 = s * s
    v2 = vh * vh - s2
    v3 = vh**3 - 3.0 * s2 * vh
    v4 = vh**4 - 6.0 * s2 * vh * vh + 3.0 * s2 * s2
    km, kv = vehicle.Km, vehicle.Kv
    p = km * kv * kv * v4 + kv * v3 + 2.0 * km * kv * k * v2 + k * vh + km * k * k
    mass = vehicle.mass_kg + float(payload_kg)
    inertia = vehicle.rotating_mass_factor * mass / vehicle.drivetrain_efficiency
    p = p - km * inertia * inertia * sa * sa
    return battery_from_electrical(vehicle, np.asarray(p))
