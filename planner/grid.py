"""The standard benchmark network: an N x N grid of terrain-labelled tracks.

This is the project's own copy of the benchmark generator used for side-by-side comparisons
with other routing engines, so that scenarios and benchmarks run without external files. It
produces exactly the same network as the shared generator script, which lives outside this
repository (``benchmarks/planner_grid.py --grid-script``), with the same topology, spacing,
elevation function, terrain rule drawn with ``random.Random(42)``, chargers and reference
vehicle, and the same query set (``random.Random(7)``); ``tests/planner/test_grid.py`` checks
the equality when that script is present.

Layout: node ``i*n + j`` (as a string) sits at row ``i`` (north) and column ``j`` (east),
``spacing_m`` apart, on geodetic coordinates around 23 deg S, 120 deg E. Each pair of
4-neighbours is joined in both directions. Elevation is a hill and a hollow,

    z(x, y) = 120 exp(-((x - 0.3)^2 + (y - 0.6)^2) / 0.03)
              - 80 exp(-((x - 0.7)^2 + (y - 0.3)^2) / 0.02)      [m],  x = i/(n-1), y = j/(n-1)

An edge whose grade exceeds 4 % is a ``ramp``; otherwise rows and columns divisible by 10 are
``haul_road``; the rest is ``farm_track`` or ``paddock`` at random. Speeds per terrain are
fixed (40, 20, 25, 12 km/h).
"""

from __future__ import annotations

import math
import random

__all__ = ["grid_network", "grid_queries", "grid_elevation_m", "TERRAIN_SPEED_KPH"]

TERRAIN_SPEED_KPH = {"haul_road": 40.0, "ramp": 20.0, "farm_track": 25.0, "paddock": 12.0}
_LAT0_DEG, _LON0_DEG, _EARTH_RADIUS_M = -23.0, 120.0, 6371000.0
_GRAVITY_MPS2 = 9.80665


def _check_n(n) -> int:
    if isinstance(n, bool) or not isinstance(n, int):
        raise ValueError(f"n must be an integer, got {n!r}")
    if n < 2:
        raise ValueError(f"n must be at least 2, got {n}")
    return n


def grid_elevation_m(i: int, j: int, n: int) -> float:
    """Elevation of grid node (i, j) [m].

    Parameters
    ----------
    i, j : int
        Row and column of the node, 0..n-1.
    n : int
        Grid size (nodes per side), at least 2.

    Returns
    -------
    float
        ``120 exp(-((x-.3)^2 + (y-.6)^2)/.03) - 80 exp(-((x-.7)^2 + (y-.3)^2)/.02)`` with
        ``x = i/(n-1)``, ``y = j/(n-1)`` [m].
    """
    x, y = i / (n - 1), j / (n - 1)
    return 120 * math.exp(-((x - 0.3) ** 2 + (y - 0.6) ** 2) / 0.03) - 80 * math.exp(
        -((x - 0.7) ** 2 + (y - 0.3) ** 2) / 0.02
    )


def _reference_vehicle() -> dict:
    """Reference electric utility vehicle, 2 t, in tractive-model form (SI units)."""
    g, eta, mass = _GRAVITY_MPS2, 0.9, 2000.0
    rolling = {"haul_road": 0.02, "ramp": 0.025, "farm_track": 0.04, "paddock": 0.08}
    return {
        "name": "reference utility EV, 2 t",
        "mass_kg": mass,
        "drivetrain_efficiency": eta,
        "Km": 6.6e-4,  # copper-loss coefficient [W/N^2]
        "Kv": round(1.2 * 1.2 / (2 * eta), 6),  # rho*Cd*Af/(2*eta) [N s^2/m^2]
        "Kt": {t: round(c * mass * g / eta, 3) for t, c in rolling.items()},  # f_rl*m*g/eta [N]
        "regen_efficiency": 0.6,
        "auxiliary_power_w": 400.0,
        "battery": {"capacity_wh": 40000.0, "soc_initial": 0.8, "soc_min": 0.1, "soc_max": 0.95},
    }


def grid_network(n: int, spacing_m: float = 500.0) -> dict:
    """The benchmark grid network as a dict in the planner's network JSON format.

    Parameters
    ----------
    n : int
        Nodes per side (at least 2): ``n*n`` nodes and ``4*n*(n-1)`` directed edges.
    spacing_m : float, optional
        Distance between neighbouring nodes [m].

    Returns
    -------
    dict
        ``{"nodes", "edges", "chargers", "vehicle"}``: nodes with ``id``, ``lat_deg``,
        ``lon_deg``, ``elevation_m``; directed edges with ``length_m``, ``terrain``,
        ``speed_mps``; six chargers (150, 50, 50, 150, 7.2 and 11 kW); the reference vehicle
        with its default battery.
    """
    n = _check_n(n)
    spacing_m = float(spacing_m)
    if not math.isfinite(spacing_m) or spacing_m <= 0:
        raise ValueError(f"spacing_m must be a positive finite number, got {spacing_m!r}")
    dlat = math.degrees(spacing_m / _EARTH_RADIUS_M)
    dlon = math.degrees(spacing_m / (_EARTH_RADIUS_M * math.cos(math.radians(_LAT0_DEG))))

    def vid(i: int, j: int) -> str:
        return str(i * n + j)

    nodes = [
        {
            "id": vid(i, j),
            "lat_deg": round(_LAT0_DEG + i * dlat, 7),
            "lon_deg": round(_LON0_DEG + j * dlon, 7),
            "elevation_m": round(grid_elevation_m(i, j, n), 3),
        }
        for i in range(n)
        for j in range(n)
    ]
    rng = random.Random(42)
    edges = []
    for i in range(n):
        for j in range(n):
            for di, dj in ((0, 1), (1, 0)):
                a, b = (i, j), (i + di, j + dj)
                if b[0] >= n or b[1] >= n:
                    continue
                dz = grid_elevation_m(*b, n) - grid_elevation_m(*a, n)
                if abs(dz) / spacing_m > 0.04:
                    terrain = "ramp"
                elif i % 10 == 0 or j % 10 == 0:
                    terrain = "haul_road"
                else:
                    terrain = rng.choice(["farm_track", "paddock"])
                speed_mps = round(TERRAIN_SPEED_KPH[terrain] / 3.6, 4)
                for s, d in ((a, b), (b, a)):
                    edges.append(
                        {
                            "source": vid(*s),
                            "target": vid(*d),
                            "length_m": spacing_m,
                            "terrain": terrain,
                            "speed_mps": speed_mps,
                        }
                    )
    sites = [
        (n // 4, n // 4, 150),
        (n // 4, 3 * n // 4, 50),
        (3 * n // 4, n // 4, 50),
        (3 * n // 4, 3 * n // 4, 150),
        (n // 2, n // 2, 7.2),
        (n // 2, 0, 11),
    ]
    chargers = [{"node": vid(i, j), "power_w": p * 1000.0} for (i, j, p) in sites]
    return {"nodes": nodes, "edges": edges, "chargers": chargers, "vehicle": _reference_vehicle()}


def grid_queries(n: int, count: int) -> list[tuple[str, str]]:
    """The benchmark query set: origin/destination pairs drawn with ``random.Random(7)``.

    Parameters
    ----------
    n : int
        Nodes per side of the grid.
    count : int
        Number of pairs drawn; pairs with origin equal to destination are dropped, so fewer
        may be returned.

    Returns
    -------
    list of (str, str)
        ``(origin, destination)`` node ids.
    """
    n = _check_n(n)
    if isinstance(count, bool) or not isinstance(count, int) or count < 0:
        raise ValueError(f"count must be a non-negative integer, got {count!r}")
    rng = random.Random(7)
    pairs = [(rng.randrange(n * n), rng.randrange(n * n)) for _ in range(count)]
    return [(str(o), str(d)) for o, d in pairs if o != d]
