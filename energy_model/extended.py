"""Extended vehicle model: acceleration, grade, regeneration and auxiliary power.

The thesis model (Eq. 3.2) holds for steady motion on flat ground. Real driving adds the
inertial force ``m*a``, the grade force ``m*g*sin(theta)``, regeneration while braking and
the auxiliary load of the vehicle's electrics. With every force referred to the battery
through the drivetrain efficiency ``eta`` (as ``Kv`` and ``Kt`` already are, method.md
section 1), the drive force and the electrical power are

    F = Kv*v^2 + Kt*(m/mass_kg)*cos(theta)
        + (m*g*sin(theta) + k_r*m*a) / eta                                   [N]
    P = Km*F^2 + F*v                                                          (Eq. 3.2 form)
    P_battery = P                        where P >= 0
              = regen_efficiency * P     where P < 0     (energy recovered)
    P_battery += auxiliary_power_w

with ``m = mass_kg + payload_kg`` and ``k_r`` the rotating-mass factor (1 = no rotating
inertia). With ``a = 0``, ``theta = 0``, no payload and no auxiliary load, ``F = Kv*v^2 + Kt``
and ``P`` is exactly Eq. 3.2 (:meth:`energy_model.tractive.TractiveModel.power`). With
``a = 0`` this is the route planner's per-edge rule (``Kt_edge = Kt*(m/mass)*cos(theta) +
m*g*sin(theta)/eta``), so a calibrated vehicle plugs into the planner through
:func:`to_planner_vehicle`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .tractive import GRAVITY_MPS2, TractiveModel

__all__ = [
    "VehicleModel",
    "drive_force",
    "electrical_power",
    "battery_power",
    "unbiased_battery_power",
    "grade_from_elevation",
    "to_planner_vehicle",
]


@dataclass(frozen=True)
class VehicleModel:
    """Parameters of the extended power model (battery-referred, SI units).

    Parameters
    ----------
    Km : float
        Copper-loss coefficient [W/N^2].
    Kv : float
        Aerodynamic coefficient referred to the battery, ``rho*Cd*Af/(2*eta)`` [N s^2/m^2].
    Kt : float
        Flat-ground rolling force referred to the battery at ``mass_kg``,
        ``f_rl*mass_kg*g/eta`` [N].
    mass_kg : float
        Vehicle mass without payload [kg].
    drivetrain_efficiency : float
        ``eta`` dividing the grade and inertial forces [-], in (0, 1].
    regen_efficiency : float
        Fraction of negative (regenerative) electrical power returned to the battery [-],
        in [0, 1] (a drivetrain that returned more than it took in is not a vehicle).
    auxiliary_power_w : float
        Constant auxiliary load (electronics, climate) [W] (>= 0).
    rotating_mass_factor : float
        Inertial mass over static mass, ``k_r`` [-] (>= 1 physically; 1 by default).
    cruise_speed_mps : float
        Speed the route planner assumes on edges without a speed [m/s] (> 0).
    """

    Km: float
    Kv: float
    Kt: float
    mass_kg: float
    drivetrain_efficiency: float = 1.0
    regen_efficiency: float = 1.0
    auxiliary_power_w: float = 0.0
    rotating_mass_factor: float = 1.0
    cruise_speed_mps: float = 10.0

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)):
                raise ValueError(f"{name} must be a number, got {value!r}")
            if not np.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value!r}")
        if self.Km < 0:
            raise ValueError(f"Km must be non-negative [W/N^2], got {self.Km!r}")
        if self.Kv < 0:
            raise ValueError(f"Kv must be non-negative [N s^2/m^2], got {self.Kv!r}")
        if self.mass_kg <= 0:
            raise ValueError(f"mass_kg must be positive [kg], got {self.mass_kg!r}")
        if not 0 < self.drivetrain_efficiency <= 1:
            raise ValueError(
                f"drivetrain_efficiency must be in (0, 1], got {self.drivetrain_efficiency!r}"
            )
        if not 0 <= self.regen_efficiency <= 1:
            raise ValueError(f"regen_efficiency must be in [0, 1], got {self.regen_efficiency!r}")
        if self.auxiliary_power_w < 0:
            raise ValueError(
                f"auxiliary_power_w must be non-negative [W], got {self.auxiliary_power_w!r}"
            )
        if self.rotating_mass_factor <= 0:
            raise ValueError(
                f"rotating_mass_factor must be positive, got {self.rotating_mass_factor!r}"
            )
        if self.cruise_speed_mps <= 0:
            raise ValueError(
                f"cruise_speed_mps must be positive [m/s], got {self.cruise_speed_mps!r}"
            )

    def tractive(self) -> TractiveModel:
        """The flat-ground, steady-speed part as the thesis model (Eq. 3.2)."""
        return TractiveModel(Km=self.Km, Kv=self.Kv, Kt=self.Kt)

    def to_dict(self) -> dict:
        """All fields as a plain dict (JSON-ready)."""
        return {k: float(v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict, terrain: str = "road") -> VehicleModel:
        """Build from :meth:`to_dict` output or from the planner's vehicle JSON.

        Parameters
        ----------
        data : dict
            Field names as in this class. ``Kt`` may be a number or a planner-style
            ``{terrain: N}`` mapping, in which case ``terrain`` selects the entry.
        terrain : str
            Terrain label to take from a ``Kt`` mapping.
        """
        if not isinstance(data, dict):
            raise ValueError(f"vehicle must be a JSON object, got {type(data).__name__}")
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"vehicle: unknown field(s) {unknown}")
        missing = [k for k in ("Km", "Kv", "Kt", "mass_kg") if k not in data]
        if missing:
            raise ValueError(f"vehicle: missing field(s) {missing}")
        values = dict(data)
        kt = values["Kt"]
        if isinstance(kt, dict):
            if terrain not in kt:
                raise ValueError(f"vehicle: Kt has no terrain {terrain!r} (has {sorted(kt)})")
            values["Kt"] = kt[terrain]
        for k, v in values.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ValueError(f"vehicle: field {k!r} must be a number, got {v!r}")
        return cls(**{k: float(v) for k, v in values.items()})


def to_planner_vehicle(model: VehicleModel, terrain: str = "road") -> dict:
    """The vehicle in the route planner's JSON form.

    Returns ``{"Km", "Kv", "Kt": {terrain: Kt}, "mass_kg", "drivetrain_efficiency",
    "regen_efficiency", "auxiliary_power_w", "cruise_speed_mps"}``. The planner's edge rule
    has no acceleration term, so ``rotating_mass_factor`` is not part of it.

    Parameters
    ----------
    model : VehicleModel
        Calibrated vehicle.
    terrain : str
        Terrain label the calibrated ``Kt`` belongs to.
    """
    if not isinstance(terrain, str) or not terrain:
        raise ValueError(f"terrain must be a non-empty string, got {terrain!r}")
    return {
        "Km": float(model.Km),
        "Kv": float(model.Kv),
        "Kt": {terrain: float(model.Kt)},
        "mass_kg": float(model.mass_kg),
        "drivetrain_efficiency": float(model.drivetrain_efficiency),
        "regen_efficiency": float(model.regen_efficiency),
        "auxiliary_power_w": float(model.auxiliary_power_w),
        "cruise_speed_mps": float(model.cruise_speed_mps),
    }


def _arrays(speed, acceleration, slope_rad):
    v = np.asarray(speed, dtype=float)
    a = np.asarray(acceleration, dtype=float)
    th = np.asarray(slope_rad, dtype=float)
    for label, arr in (("speed", v), ("acceleration", a), ("slope_rad", th)):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{label} contains NaN or infinite values")
    if np.any(np.abs(th) >= np.pi / 2):
        raise ValueError("slope_rad must lie strictly within (-pi/2, pi/2)")
    try:
        v, a, th = np.broadcast_arrays(v, a, th)
    except ValueError as exc:
        raise ValueError(
            f"speed, acceleration and slope_rad cannot be broadcast together: {exc}"
        ) from None
    return v, a, th


def drive_force(model: VehicleModel, speed, acceleration=0.0, slope_rad=0.0, payload_kg=0.0):
    """Drive force referred to the battery [N].

    ``F = Kv*v^2 + Kt*(m/mass_kg)*cos(theta) + (m*g*sin(theta) + k_r*m*a)/eta``,
    ``m = mass_kg + payload_kg``.

    Parameters
    ----------
    model : VehicleModel
        Vehicle parameters.
    speed : array_like
        Speed over ground [m/s].
    acceleration : array_like
        Longitudinal (tangential) acceleration [m/s^2].
    slope_rad : array_like
        Road grade angle ``theta``, positive uphill [rad].
    payload_kg : float
        Mass carried in addition to ``mass_kg`` [kg].
    """
    v, a, th = _arrays(speed, acceleration, slope_rad)
    m = model.mass_kg + float(payload_kg)
    if not m > 0:
        raise ValueError(f"payload_kg gives a non-positive total mass: {m!r} kg")
    eta = model.drivetrain_efficiency
    f = (
        model.Kv * v * v
        + model.Kt * (m / model.mass_kg) * np.cos(th)
        + (m * GRAVITY_MPS2 * np.sin(th) + model.rotating_mass_factor * m * a) / eta
    )
    return f


def electrical_power(model: VehicleModel, speed, acceleration=0.0, slope_rad=0.0, payload_kg=0.0):
    """Electrical drive power before regeneration losses, ``P = Km*F^2 + F*v`` [W].

    Negative where the vehicle brakes or rolls downhill. Equals Eq. 3.2 when
    ``acceleration = slope_rad = payload_kg = 0``.
    """
    v = np.asarray(speed, dtype=float)
    f = drive_force(model, speed, acceleration, slope_rad, payload_kg)
    v = np.broadcast_to(v, f.shape)
    return model.Km * f * f + f * v


def _battery_from_electrical(model: VehicleModel, p):
    p = np.where(p < 0, model.regen_efficiency * p, p) + model.auxiliary_power_w
    return p if p.ndim else float(p)


def battery_power(model: VehicleModel, speed, acceleration=0.0, slope_rad=0.0, payload_kg=0.0):
    """Battery power of the extended model [W] (positive = discharge).

    ``P_battery = P`` where ``P >= 0``, ``regen_efficiency*P`` where ``P < 0``, plus
    ``auxiliary_power_w``; ``P = Km*F^2 + F*v`` with ``F`` from :func:`drive_force`.

    Parameters
    ----------
    model : VehicleModel
        Vehicle parameters.
    speed : array_like
        Speed over ground [m/s].
    acceleration : array_like
        Longitudinal acceleration [m/s^2].
    slope_rad : array_like
        Road grade angle, positive uphill [rad].
    payload_kg : float
        Mass carried in addition to ``mass_kg`` [kg].

    Returns
    -------
    numpy.ndarray or float
        Battery power [W], broadcast shape of the inputs (float for scalar input).
    """
    p = electrical_power(model, speed, acceleration, slope_rad, payload_kg)
    return _battery_from_electrical(model, p)


def unbiased_battery_power(
    model: VehicleModel, speed_estimate, sigma_v, acceleration=0.0, slope_rad=0.0, *, sigma_a=0.0
):
    """Battery power with the speed-noise bias removed (Hermite correction, method.md 2).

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
    model : VehicleModel
        Vehicle parameters.
    speed_estimate : array_like
        Noisy speed estimate ``vh`` [m/s].
    sigma_v : float or array_like
        Standard deviation of the speed estimate [m/s] (>= 0).
    acceleration, slope_rad : array_like
        As in :func:`battery_power` [m/s^2], [rad].
    sigma_a : float or array_like
        Standard deviation of the acceleration estimate [m/s^2] (>= 0).
    """
    s = np.asarray(sigma_v, dtype=float)
    if not np.all(np.isfinite(s)) or np.any(s < 0):
        raise ValueError("sigma_v must be finite and non-negative")
    sa = np.asarray(sigma_a, dtype=float)
    if not np.all(np.isfinite(sa)) or np.any(sa < 0):
        raise ValueError("sigma_a must be finite and non-negative")
    vh = np.asarray(speed_estimate, dtype=float)
    k = drive_force(model, 0.0 * vh, acceleration, slope_rad)
    vh = np.broadcast_to(vh, k.shape)
    s2 = s * s
    v2 = vh * vh - s2
    v3 = vh**3 - 3.0 * s2 * vh
    v4 = vh**4 - 6.0 * s2 * vh * vh + 3.0 * s2 * s2
    km, kv = model.Km, model.Kv
    p = km * kv * kv * v4 + kv * v3 + 2.0 * km * kv * k * v2 + k * vh + km * k * k
    inertia = model.rotating_mass_factor * model.mass_kg / model.drivetrain_efficiency
    p = p - km * inertia * inertia * sa * sa
    return _battery_from_electrical(model, np.asarray(p))


def grade_from_elevation(distance_m, elevation_m, window_m=100.0, max_grade=0.3):
    """Road grade angle from elevation samples along the path, ``sin(theta) = dz/ds``.

    The elevation is resampled on a regular distance grid (``window_m/20`` spacing), smoothed
    with a centred moving average of ``window_m`` (which removes integer-metre quantisation
    and update steps), differentiated in distance and interpolated back to the samples.
    Elevation changes while standing still (``ds = 0``) carry no grade.

    Parameters
    ----------
    distance_m : array_like
        Cumulative distance along the path, non-decreasing [m].
    elevation_m : array_like
        Elevation at each sample [m].
    window_m : float
        Smoothing length along the path [m] (> 0).
    max_grade : float
        Clip ``|sin(theta)|`` to this value [-].

    Returns
    -------
    numpy.ndarray
        Grade angle ``theta`` [rad] per sample.
    """
    s = np.asarray(distance_m, dtype=float)
    z = np.asarray(elevation_m, dtype=float)
    if s.ndim != 1 or z.shape != s.shape:
        raise ValueError("distance_m and elevation_m must be 1-D arrays of the same length")
    if not (np.all(np.isfinite(s)) and np.all(np.isfinite(z))):
        raise ValueError("distance_m and elevation_m must be finite")
    if s.size > 1 and np.any(np.diff(s) < 0):
        raise ValueError("distance_m must be non-decreasing")
    window_m = float(window_m)
    if not np.isfinite(window_m) or window_m <= 0:
        raise ValueError(f"window_m must be positive [m], got {window_m!r}")
    if s.size < 2 or s[-1] - s[0] < window_m:
        return np.zeros_like(s)
    step = window_m / 20.0
    grid = np.arange(s[0], s[-1] + step, step)
    # Several samples may share a distance (standstill): take the last elevation there.
    keep = np.r_[np.diff(s) > 0, True]
    zi = np.interp(grid, s[keep], z[keep])
    n = 21
    pad = np.pad(zi, (n // 2, n // 2), mode="edge")
    zs = np.convolve(pad, np.ones(n) / n, mode="valid")
    slope = np.gradient(zs, grid)
    sin = np.clip(np.interp(s, grid, slope), -max_grade, max_grade)
    return np.arcsin(sin)
