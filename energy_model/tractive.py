"""Tractive power of an electric vehicle in steady motion (thesis Eq. 2.1-2.5, 3.2).

The electrical input power of a brushed-DC drivetrain at constant speed ``v`` is

    P(v) = Km * (Kv * v**2 + Kt)**2 + (Kv * v**2 + Kt) * v          (Eq. 3.2)

with ``Kv = rho*Cd*Af / (2*eta_dr)`` (aerodynamics), ``Kt = (f_rl*m*g*cos(theta) +
m*g*sin(theta)) / eta_dr`` (rolling and grade) and ``Km = Ra * (R / (K*r_dr))**2``
(copper loss).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GRAVITY_MPS2 = 9.80665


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
        Rolling-and-grade force, divided by drivetrain efficiency [N].
    """

    Km: float
    Kv: float
    Kt: float

    def __post_init__(self) -> None:
        for name in ("Km", "Kv", "Kt"):
            value = getattr(self, name)
            if not np.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value!r}")
        if self.Km < 0:
            raise ValueError(f"Km must be non-negative, got {self.Km!r}")
        if self.Kv < 0:
            raise ValueError(f"Kv must be non-negative, got {self.Kv!r}")

    def force(self, speed):
        """Drive force referred to the battery, ``Kv*v^2 + Kt`` [N]."""
        v = np.asarray(speed, dtype=float)
        return self.Kv * v * v + self.Kt

    def power(self, speed):
        """Electrical input power at constant speed, Eq. 3.2.

        Parameters
        ----------
        speed : array_like
            Vehicle speed over ground [m/s].

        Returns
        -------
        numpy.ndarray or float
            Electrical input power [W]; same shape as ``speed``.
        """
        v = np.asarray(speed, dtype=float)
        f = self.Kv * v * v + self.Kt
        p = self.Km * f * f + f * v
        return p if p.ndim else float(p)
