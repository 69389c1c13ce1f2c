"""Tractive power of an electric vehicle in steady motion (thesis Eq. 2.1-2.5, 3.2).

Traction force on a slope ``theta`` without acceleration (Eq. 2.1-2.3)::

    f_tr = 0.5*rho*Cd*Af*v**2 + f_rl*m*g*cos(theta) + m*g*sin(theta)

Brushed-DC motor (Eq. 2.4-2.5): electrical input power ``P_in = I**2*Ra + K*I*w_m`` with
the motor torque ``K*I = f_tr*R / (r_dr*eta_dr)`` and the motor shaft speed
``w_m = v*r_dr/R``. Symbols:

===========  ==============================================  ==========
symbol       meaning                                          unit
===========  ==============================================  ==========
``I``        armature current                                 [A]
``Ra``       armature resistance                              [ohm]
``K``        motor torque constant (= back-EMF constant)      [N m/A]
``w_m``      motor shaft angular speed                        [rad/s]
``R``        wheel radius                                     [m]
``r_dr``     gear ratio, motor turns per wheel turn           [-]
``eta_dr``   drivetrain efficiency (gearbox and wheels)       [-]
===========  ==============================================  ==========

Hence ``K*I*w_m = f_tr*v/eta_dr`` and ``I**2*Ra = Ra*(R/(K*r_dr))**2 * (f_tr/eta_dr)**2``;
with ``F = f_tr/eta_dr = Kv*v**2 + Kt`` the electrical input power is

    P(v) = Km * (Kv * v**2 + Kt)**2 + (Kv * v**2 + Kt) * v          (Eq. 3.2)

    Kv = rho*Cd*Af / (2*eta_dr)                        (aerodynamics)
    Kt = (f_rl*m*g*cos(theta) + m*g*sin(theta)) / eta_dr  (rolling and grade)
    Km = Ra * (R / (K*r_dr))**2                        (copper loss)

When the force is shared equally by ``n`` identical motors (a skid-steer robot has two), the
copper loss is ``n * Ra * (R/(K*r_dr))**2 * (F/n)**2``, i.e. ``Km`` is divided by ``n``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .checks import finite_number

GRAVITY_MPS2 = 9.80665
"""Standard gravity [m/s^2]."""

AIR_DENSITY_KGPM3 = 1.225
"""Air density of the ISA atmosphere at sea level, 15 degC [kg/m^3]."""


def _efficiency(name: str, value) -> float:
    x = finite_number(name, value)
    if not 0 < x <= 1:
        raise ValueError(f"{name} must be in (0, 1], got {value!r}")
    return x


def _slope(value) -> float:
    x = finite_number("slope_rad", value)
    if not -math.pi / 2 < x < math.pi / 2:
        raise ValueError(f"slope_rad must lie strictly between -pi/2 and pi/2, got {value!r}")
    return x


def aerodynamic_coefficient(
    drag_coefficient, frontal_area_m2, drivetrain_efficiency, air_density_kgpm3=AIR_DENSITY_KGPM3
) -> float:
    """Aerodynamic coefficient ``Kv = rho*Cd*Af / (2*eta_dr)`` (Eq. 2.2, 3.2).

    Parameters
    ----------
    drag_coefficient : float
        Aerodynamic drag coefficient ``Cd`` [-].
    frontal_area_m2 : float
        Frontal area ``Af`` [m^2].
    drivetrain_efficiency : float
        Drivetrain efficiency ``eta_dr``, in (0, 1] [-].
    air_density_kgpm3 : float
        Air density ``rho`` [kg/m^3].

    Returns
    -------
    float
        ``Kv`` [N s^2/m^2] (battery-side force per squared speed).
    """
    cd = finite_number("drag_coefficient", drag_coefficient, nonnegative=True)
    af = finite_number("frontal_area_m2", frontal_area_m2, nonnegative=True)
    eta = _efficiency("drivetrain_efficiency", drivetrain_efficiency)
    rho = finite_number("air_density_kgpm3", air_density_kgpm3, nonnegative=True)
    return rho * cd * af / (2.0 * eta)


def traction_coefficient(
    rolling_coefficient, mass_kg, drivetrain_efficiency, slope_rad=0.0
) -> float:
    """Rolling-and-grade coefficient ``Kt = m*g*(f_rl*cos(theta) + sin(theta)) / eta_dr``.

    Eq. 2.3, 3.2. Negative on a downhill steeper than ``atan(f_rl)`` (regeneration).

    Parameters
    ----------
    rolling_coefficient : float
        Rolling-resistance coefficient ``f_rl`` of the terrain [-].
    mass_kg : float
        Vehicle mass ``m`` [kg].
    drivetrain_efficiency : float
        Drivetrain efficiency ``eta_dr``, in (0, 1] [-].
    slope_rad : float
        Road slope ``theta``, positive uphill [rad].

    Returns
    -------
    float
        ``Kt`` [N].
    """
    frl = finite_number("rolling_coefficient", rolling_coefficient, nonnegative=True)
    m = finite_number("mass_kg", mass_kg, positive=True)
    eta = _efficiency("drivetrain_efficiency", drivetrain_efficiency)
    theta = _slope(slope_rad)
    return m * GRAVITY_MPS2 * (frl * math.cos(theta) + math.sin(theta)) / eta


def copper_loss_coefficient(
    armature_resistance_ohm,
    torque_constant_nm_per_a,
    wheel_radius_m,
    gear_ratio,
    motor_count: int = 1,
) -> float:
    """Copper-loss coefficient ``Km = Ra*(R/(K*r_dr))**2 / n`` (Eq. 2.4-2.5, 3.2).

    From ``P_in = I**2*Ra + K*I*w_m`` and ``K*I = f_tr*R/(r_dr*eta_dr)``: the current per unit
    battery-side force ``F = f_tr/eta_dr`` is ``R/(K*r_dr)``, so the loss is ``Km*F**2``.

    Parameters
    ----------
    armature_resistance_ohm : float
        Armature resistance ``Ra`` of one motor [ohm].
    torque_constant_nm_per_a : float
        Torque constant ``K`` of one motor [N m/A].
    wheel_radius_m : float
        Wheel radius ``R`` [m].
    gear_ratio : float
        Gear ratio ``r_dr``, motor turns per wheel turn [-].
    motor_count : int
        Number ``n`` of identical motors sharing the force equally [-].

    Returns
    -------
    float
        ``Km`` [W/N^2].
    """
    ra = finite_number("armature_resistance_ohm", armature_resistance_ohm, nonnegative=True)
    k = finite_number("torque_constant_nm_per_a", torque_constant_nm_per_a, positive=True)
    r = finite_number("wheel_radius_m", wheel_radius_m, positive=True)
    g = finite_number("gear_ratio", gear_ratio, positive=True)
    if isinstance(motor_count, bool) or not isinstance(motor_count, (int, np.integer)):
        raise ValueError(f"motor_count must be a positive integer, got {motor_count!r}")
    if motor_count < 1:
        raise ValueError(f"motor_count must be a positive integer, got {motor_count!r}")
    return ra * (r / (k * g)) ** 2 / int(motor_count)


def tractive_power(speed, Km, Kv, Kt):
    """Electrical input power at constant speed, Eq. 3.2, as a pure function.

    ``P(v) = Km*(Kv*v^2 + Kt)^2 + (Kv*v^2 + Kt)*v``.

    Parameters
    ----------
    speed : array_like
        Vehicle speed over ground [m/s].
    Km : float or array_like
        Copper-loss coefficient [W/N^2].
    Kv : float or array_like
        Aerodynamic coefficient [N s^2/m^2].
    Kt : float or array_like
        Rolling-and-grade coefficient [N].

    Returns
    -------
    numpy.ndarray
        Electrical input power [W], broadcast shape of the inputs.
    """
    v = np.asarray(speed, dtype=float)
    f = Kv * v * v + Kt
    return Km * f * f + f * v


_POWER_BLOCK = 1 << 14


def _power_inplace(v, km, kv, kt, out=None, scratch=None):
    """Eq. 3.2 with in-place arithmetic: ``f = kv*v*v + kt; p = f*v + km*f*f``."""
    f = np.multiply(v, v, out=scratch)
    f *= kv
    f += kt
    p = np.multiply(f, v, out=out)
    f *= f
    f *= km
    p += f
    return p


@dataclass(frozen=True)
class TractiveModel:
    """Calibrated tractive-power model, Eq. 3.2.

    Parameters
    ----------
    Km : float
        Copper-loss coefficient [W/N^2].
    Kv : float
        Aerodynamic coefficient [N s^2/m^2].
    Kt : float
        Rolling-and-grade force, divided by drivetrain efficiency [N]; may be negative on a
        downhill.
    """

    Km: float
    Kv: float
    Kt: float

    def __post_init__(self) -> None:
        for name in ("Km", "Kv", "Kt"):
            value = getattr(self, name)
            try:
                x = float(value)
            except (TypeError, ValueError):
                raise ValueError(f"{name} must be a real number, got {value!r}") from None
            if not math.isfinite(x):
                raise ValueError(f"{name} must be finite, got {value!r}")
            object.__setattr__(self, name, x)
        if self.Km < 0:
            raise ValueError(f"Km must be non-negative, got {self.Km!r}")
        if self.Kv < 0:
            raise ValueError(f"Kv must be non-negative, got {self.Kv!r}")

    @classmethod
    def from_physical(
        cls,
        *,
        mass_kg,
        drag_coefficient,
        frontal_area_m2,
        rolling_coefficient,
        drivetrain_efficiency,
        armature_resistance_ohm,
        torque_constant_nm_per_a,
        wheel_radius_m,
        gear_ratio,
        air_density_kgpm3=AIR_DENSITY_KGPM3,
        slope_rad=0.0,
        motor_count: int = 1,
    ) -> TractiveModel:
        """Model from physical parameters (Eq. 2.1-2.5, 3.2).

        Parameters
        ----------
        mass_kg : float
            Vehicle mass [kg].
        drag_coefficient : float
            Aerodynamic drag coefficient ``Cd`` [-].
        frontal_area_m2 : float
            Frontal area ``Af`` [m^2].
        rolling_coefficient : float
            Rolling-resistance coefficient ``f_rl`` [-].
        drivetrain_efficiency : float
            Drivetrain efficiency ``eta_dr`` [-].
        armature_resistance_ohm : float
            Armature resistance ``Ra`` of one motor [ohm].
        torque_constant_nm_per_a : float
            Motor torque constant ``K`` [N m/A].
        wheel_radius_m : float
            Wheel radius ``R`` [m].
        gear_ratio : float
            Gear ratio ``r_dr`` (motor turns per wheel turn) [-].
        air_density_kgpm3 : float
            Air density ``rho`` [kg/m^3].
        slope_rad : float
            Slope ``theta``, positive uphill [rad].
        motor_count : int
            Number of identical motors sharing the force equally [-].

        Returns
        -------
        TractiveModel
        """
        return cls(
            Km=copper_loss_coefficient(
                armature_resistance_ohm,
                torque_constant_nm_per_a,
                wheel_radius_m,
                gear_ratio,
                motor_count,
            ),
            Kv=aerodynamic_coefficient(
                drag_coefficient, frontal_area_m2, drivetrain_efficiency, air_density_kgpm3
            ),
            Kt=traction_coefficient(rolling_coefficient, mass_kg, drivetrain_efficiency, slope_rad),
        )

    def with_slope_and_payload(
        self, *, mass_kg, payload_kg=0.0, slope_rad=0.0, drivetrain_efficiency
    ) -> TractiveModel:
        """The same vehicle carrying a payload on a slope.

        ``self.Kt`` is taken as the flat-ground value of the empty vehicle of mass
        ``mass_kg``; with ``m = mass_kg + payload_kg``::

            Kt' = Kt * (m / mass_kg) * cos(theta) + m * g * sin(theta) / eta_dr

        (rolling force scales with the normal load, plus the grade force; the route planner
        uses the same rule). ``Km`` and ``Kv`` are unchanged.

        Parameters
        ----------
        mass_kg : float
            Mass of the empty vehicle for which ``Kt`` was calibrated [kg].
        payload_kg : float
            Payload [kg], non-negative.
        slope_rad : float
            Slope, positive uphill [rad].
        drivetrain_efficiency : float
            Drivetrain efficiency ``eta_dr`` [-].

        Returns
        -------
        TractiveModel
        """
        m0 = finite_number("mass_kg", mass_kg, positive=True)
        payload = finite_number("payload_kg", payload_kg, nonnegative=True)
        theta = _slope(slope_rad)
        eta = _efficiency("drivetrain_efficiency", drivetrain_efficiency)
        m = m0 + payload
        kt = self.Kt * (m / m0) * math.cos(theta) + m * GRAVITY_MPS2 * math.sin(theta) / eta
        return TractiveModel(Km=self.Km, Kv=self.Kv, Kt=kt)

    def force(self, speed):
        """Drive force referred to the battery, ``F = Kv*v^2 + Kt`` [N].

        Parameters
        ----------
        speed : array_like
            Vehicle speed over ground [m/s].

        Returns
        -------
        numpy.ndarray or float
            Force [N]; same shape as ``speed`` (float for a scalar).
        """
        v = np.asarray(speed, dtype=float)
        f = self.Kv * v * v + self.Kt
        return f if f.ndim else float(f)

    def power(self, speed):
        """Electrical input power at constant speed, Eq. 3.2.

        Parameters
        ----------
        speed : array_like
            Vehicle speed over ground [m/s].

        Returns
        -------
        numpy.ndarray or float
            Electrical input power [W]; same shape as ``speed`` (float for a scalar).
        """
        v = np.asarray(speed, dtype=float)
        if v.size <= _POWER_BLOCK:
            p = _power_inplace(v, self.Km, self.Kv, self.Kt)
            return p if np.ndim(p) else float(p)
        # Large arrays: cache-sized blocks, the same operations in the same order (so every
        # element equals its scalar evaluation exactly), about half the memory traffic.
        flat = v.reshape(-1)
        out = np.empty(flat.shape)
        scratch = np.empty(_POWER_BLOCK)
        for start in range(0, flat.shape[0], _POWER_BLOCK):
            block = flat[start : start + _POWER_BLOCK]
            _power_inplace(
                block,
                self.Km,
                self.Kv,
                self.Kt,
                out=out[start : start + _POWER_BLOCK],
                scratch=scratch[: block.shape[0]],
            )
        return out.reshape(v.shape)

    def power_derivative(self, speed):
        """``dP/dv = 4*Km*Kv^2*v^3 + 3*Kv*v^2 + 4*Km*Kv*Kt*v + Kt`` [W s/m].

        Parameters
        ----------
        speed : array_like
            Vehicle speed over ground [m/s].

        Returns
        -------
        numpy.ndarray or float
            Derivative of Eq. 3.2 with respect to speed; same shape as ``speed``.
        """
        v = np.asarray(speed, dtype=float)
        km, kv, kt = self.Km, self.Kv, self.Kt
        d = 4 * km * kv * kv * v**3 + 3 * kv * v * v + 4 * km * kv * kt * v + kt
        return d if d.ndim else float(d)
