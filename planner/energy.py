"""Per-edge energy and time from the calibrated vehicle, and charging time.

Edge energy is the battery power of :func:`energy_model.power.battery_power` at zero
acceleration, times the edge time: with ``sin(theta) = dz / length_m`` from the node
elevations and ``m = mass_kg + payload_kg``,

    Kt_edge = Kt[terrain] * (m / mass_kg) * cos(theta) + m * g * sin(theta) / drivetrain_efficiency
    P = Km*(Kv*v^2 + Kt_edge)^2 + (Kv*v^2 + Kt_edge)*v                        (Eq. 3.2)
    P_battery = P                  if P >= 0
              = regen_efficiency*P if P < 0
    energy_wh = (P_battery + auxiliary_power_w) * (length_m / v) / 3600

with ``v`` the edge's ``speed_mps`` or else the vehicle's ``cruise_speed_mps``.
"""

from __future__ import annotations

import math

import numpy as np

from energy_model.power import battery_power
from energy_model.vehicle import Vehicle, VehicleError, parse_vehicle

from .errors import NetworkFormatError, UnknownTerrain

__all__ = [
    "edge_energy_wh",
    "edge_time_s",
    "edge_speed_mps",
    "charge_time_s",
    "as_vehicle",
    "ChargeCurve",
]


def as_vehicle(vehicle) -> Vehicle:
    """The :class:`~energy_model.vehicle.Vehicle` of a model or a dict.

    Raises
    ------
    NetworkFormatError
        A field is wrong; the message and ``field`` name it (``"vehicle.Kt.yard"``).
    """
    try:
        return parse_vehicle(vehicle)
    except VehicleError as err:
        raise NetworkFormatError(str(err), field=err.field) from None


def edge_speed_mps(network, vehicle) -> np.ndarray:
    """Speed on each edge [m/s]: the edge's ``speed_mps``, else ``vehicle.cruise_speed_mps``.

    Raises
    ------
    NetworkFormatError
        An edge has no speed and the vehicle no cruise speed (names the edge).
    """
    vehicle = as_vehicle(vehicle)
    v = network.speed_mps.copy()
    missing = np.isnan(v)
    if missing.any():
        if vehicle.cruise_speed_mps is None:
            i = int(np.flatnonzero(missing)[0])
            s, t = network.edge_keys[i]
            raise NetworkFormatError(
                f"edges[{i}].speed_mps: edge {s!r} -> {t!r} has no speed_mps and "
                "vehicle.cruise_speed_mps is not given",
                field="vehicle.cruise_speed_mps",
            )
        v[missing] = vehicle.cruise_speed_mps
    return v


def edge_time_s(network, vehicle) -> np.ndarray:
    """Travel time of each edge, ``length_m / v`` [s], in ``network.edge_keys`` order."""
    vehicle = as_vehicle(vehicle)
    key = ("time", vehicle.cruise_speed_mps)
    cache = network.cache()
    t = cache.get(key)
    if t is None:
        t = network.length_m / edge_speed_mps(network, vehicle)
        t.setflags(write=False)
        cache[key] = t
    return t


def edge_energy_wh(network, vehicle, payload_kg: float = 0.0) -> np.ndarray:
    """Battery energy drawn on each edge [Wh] (negative where regeneration exceeds auxiliaries).

    Parameters
    ----------
    network : Network
        The loaded network.
    vehicle : Vehicle or dict
        Calibrated vehicle (``Km`` [W/N^2], ``Kv`` [N s^2/m^2], ``Kt`` per terrain [N],
        ``mass_kg``, efficiencies, ``auxiliary_power_w`` [W], ``cruise_speed_mps``).
    payload_kg : float
        Payload carried [kg].

    Returns
    -------
    numpy.ndarray
        Energy per edge [Wh] in ``network.edge_keys`` order (read-only, cached on the network
        per vehicle and payload).

    Raises
    ------
    UnknownTerrain
        An edge's terrain has no ``Kt`` in the vehicle (names the edge and the terrain).
    """
    vehicle = as_vehicle(vehicle)
    payload_kg = float(payload_kg)
    if not (math.isfinite(payload_kg) and payload_kg >= 0):
        raise NetworkFormatError(
            f"payload_kg: must be non-negative and finite, got {payload_kg!r}", field="payload_kg"
        )
    key = ("energy", vehicle.physics_key(), payload_kg)
    cache = network.cache()
    hit = cache.get(key)
    if hit is not None:
        return hit
    for code, name in enumerate(network.terrain_names):
        if name not in vehicle.Kt:
            i = int(np.flatnonzero(network.terrain_code == code)[0])
            s, t = network.edge_keys[i]
            raise UnknownTerrain(
                name, field=f"edges[{i}].terrain", known=vehicle.Kt.keys(), edge=(s, t)
            )
    v = edge_speed_mps(network, vehicle)
    slope_rad = np.arcsin(np.clip(network.dz_m / network.length_m, -1.0, 1.0))
    terrain = np.asarray(network.terrain_names, dtype=str)[network.terrain_code]
    p_batt = battery_power(vehicle, v, 0.0, slope_rad, payload_kg, terrain=terrain)
    e = np.asarray(p_batt, dtype=float) * (network.length_m / v) / 3600.0
    e.setflags(write=False)
    cache[key] = e
    return e


class ChargeCurve:
    """Charging time of one charger as a function of state of charge.

    Power at SoC ``q`` (fraction) is ``min(power_w, curve(q))`` with the curve piecewise linear
    in ``q`` and extended constant outside its SoC range; constant ``power_w`` without a curve.
    ``phi(s_wh)`` is the cumulative time ``int_0^s dE / P`` [s] with ``E`` in Wh, exact for the
    piecewise-linear power (``ln`` on segments with a slope).

    Parameters
    ----------
    power_w : float
        Rated power [W].
    curve : sequence of (soc, power_w) or None
        Power curve, power non-increasing in soc.
    capacity_wh : float
        Battery capacity [Wh], to turn soc fractions into Wh.

    Attributes
    ----------
    constant : bool
        True for a constant-power charger (no curve).
    breakpoints_wh : numpy.ndarray
        Stored energies of the curve's breakpoints, ``min(power_w, curve)`` included [Wh].
    breakpoint_power_w : numpy.ndarray
        Charging power at each breakpoint [W].
    breakpoint_time_s : numpy.ndarray
        Cumulative charging time from empty to each breakpoint, ``phi`` (curves only) [s].
    p_max, p_min : float
        Highest and lowest charging power [W].
    """

    def __init__(self, power_w: float, curve, capacity_wh: float):
        self.power_w = float(power_w)
        self.capacity_wh = float(capacity_wh)
        if curve is None:
            self.constant = True
            self.breakpoints_wh = np.array([0.0])
            self.breakpoint_power_w = np.array([self.power_w])
        else:
            self.constant = False
            pts = sorted((float(a) * self.capacity_wh, float(b)) for a, b in curve)
            cap = self.power_w
            # min(power_w, curve): insert the crossing points, then clip
            ss, pp = [pts[0][0]], [min(pts[0][1], cap)]
            for (s0, p0), (s1, p1) in zip(pts, pts[1:], strict=False):
                if (p0 - cap) * (p1 - cap) < 0:
                    sc = s0 + (cap - p0) * (s1 - s0) / (p1 - p0)
                    ss.append(sc)
                    pp.append(cap)
                ss.append(s1)
                pp.append(min(p1, cap))
            self.breakpoints_wh = np.array(ss)
            self.breakpoint_power_w = np.array(pp)
            # cumulative phi at breakpoints, phi(s[0]) = s[0]*3600/p[0]
            phi = [self.breakpoints_wh[0] * 3600.0 / self.breakpoint_power_w[0]]
            for k in range(1, len(self.breakpoints_wh)):
                phi.append(
                    phi[-1] + self._seg(k - 1, self.breakpoints_wh[k - 1], self.breakpoints_wh[k])
                )
            self.breakpoint_time_s = np.array(phi)
        self.p_max = float(self.breakpoint_power_w.max()) if not self.constant else self.power_w
        self.p_min = float(self.breakpoint_power_w.min()) if not self.constant else self.power_w

    def _seg(self, k, a, b):
        s0, s1, p0, p1 = (
            self.breakpoints_wh[k],
            self.breakpoints_wh[k + 1],
            self.breakpoint_power_w[k],
            self.breakpoint_power_w[k + 1],
        )
        slope = (p1 - p0) / (s1 - s0)
        pa = p0 + slope * (a - s0)
        if abs(slope) * (b - a) < 1e-12 * pa:
            return (b - a) * 3600.0 / pa
        pb = p0 + slope * (b - s0)
        return 3600.0 * math.log(pb / pa) / slope

    def power(self, s_wh: float) -> float:
        """Charging power at SoC ``s_wh`` [W]."""
        if self.constant:
            return self.power_w
        return float(np.interp(s_wh, self.breakpoints_wh, self.breakpoint_power_w))

    def phi(self, s_wh: float) -> float:
        """Cumulative charging time to SoC ``s_wh`` from empty [s]."""
        if self.constant:
            return s_wh * 3600.0 / self.power_w
        s = self.breakpoints_wh
        if s_wh <= s[0]:
            return s_wh * 3600.0 / self.breakpoint_power_w[0]
        if s_wh >= s[-1]:
            return (
                self.breakpoint_time_s[-1] + (s_wh - s[-1]) * 3600.0 / self.breakpoint_power_w[-1]
            )
        k = int(np.searchsorted(s, s_wh, side="right") - 1)
        return self.breakpoint_time_s[k] + self._seg(k, s[k], s_wh)

    def time(self, s_from_wh: float, s_to_wh: float) -> float:
        """Time to charge from ``s_from_wh`` to ``s_to_wh`` [s] (0 if ``s_to <= s_from``)."""
        if s_to_wh <= s_from_wh:
            return 0.0
        if self.constant:
            return (s_to_wh - s_from_wh) * 3600.0 / self.power_w
        return self.phi(s_to_wh) - self.phi(s_from_wh)


def charge_time_s(power_w, curve, capacity_wh, soc_from, soc_to) -> float:
    """Charging time from ``soc_from`` to ``soc_to`` [s].

    Constant charger: ``energy_wh * 3600 / power_w`` with ``energy_wh = (soc_to - soc_from) *
    capacity_wh``. With a curve (power non-increasing in SoC, piecewise linear): the exact
    integral ``3600 * int dE / P(soc)``, on a linear segment ``P = a + b*E``:
    ``3600 * ln(P(E2)/P(E1)) / b``.

    Parameters
    ----------
    power_w : float
        Rated power [W].
    curve : sequence of (soc, power_w) or None
        Power curve (soc as fraction 0-1).
    capacity_wh : float
        Battery capacity [Wh].
    soc_from, soc_to : float
        State of charge before and after [-].

    Returns
    -------
    float
        Charging time [s].
    """
    for name, value in (("power_w", power_w), ("capacity_wh", capacity_wh)):
        if not (math.isfinite(float(value)) and float(value) > 0):
            raise ValueError(f"{name} must be positive and finite, got {value!r}")
    for name, value in (("soc_from", soc_from), ("soc_to", soc_to)):
        if not (math.isfinite(float(value)) and 0.0 <= float(value) <= 1.0):
            raise ValueError(f"{name} must lie in [0, 1], got {value!r}")
    if soc_to < soc_from:
        raise ValueError(f"soc_to ({soc_to}) must not be below soc_from ({soc_from})")
    cc = ChargeCurve(power_w, curve, capacity_wh)
    return cc.time(soc_from * capacity_wh, soc_to * capacity_wh)
