"""A seeded synthetic fleet: vehicle-days of 1 Hz GNSS logs with trips separated by gaps.

Each vehicle-day is a sequence of trips; between two trips the logger is off for a gap of
several minutes (no rows), which is where :func:`energy_model.fleet.split_trips` cuts. A
trip starts and ends at standstill; its speed follows smooth segments (accelerate, cruise
at a random speed, brake, short stop) and its heading a slow random walk. Positions carry
white Gaussian noise of ``noise_m`` on both axes and the elevation a gentle slope along the
way. Times are seconds from the start of the day.
"""

from __future__ import annotations

import numpy as np

from ..trace import Trace

__all__ = ["synthetic_trip", "synthetic_vehicle_day"]

EARTH_RADIUS_M = 6_371_000.0


def _rng(seed):
    return seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)


def synthetic_trip(n_s: int, seed=0, *, cruise_mps: float = 6.0) -> tuple[np.ndarray, ...]:
    """True speed [m/s], heading [rad] and grade [-] of one trip of ``n_s`` seconds at 1 Hz.

    Parameters
    ----------
    n_s : int
        Trip duration [s] (>= 20).
    seed : int or numpy.random.Generator
        Random seed.
    cruise_mps : float
        Typical cruise speed [m/s] (> 0).

    Returns
    -------
    (speed_mps, heading_rad, grade)
        Arrays of ``n_s`` samples.
    """
    n = int(n_s)
    if n < 20:
        raise ValueError(f"n_s must be at least 20 samples, got {n_s!r}")
    if not np.isfinite(cruise_mps) or cruise_mps <= 0:
        raise ValueError(f"cruise_mps must be positive [m/s], got {cruise_mps!r}")
    rng = _rng(seed)
    target = np.zeros(n)
    i = 5
    while i < n - 10:
        length = int(rng.integers(60, 300))
        target[i : min(i + length, n - 10)] = cruise_mps * rng.uniform(0.6, 1.3)
        i += length + int(rng.integers(0, 20))  # a short stop between segments
    # First-order response (time constant 6 s): smooth acceleration and braking.
    speed = np.zeros(n)
    for k in range(1, n):
        speed[k] = speed[k - 1] + (target[k] - speed[k - 1]) / 6.0
    speed[-3:] = 0.0
    heading = np.cumsum(rng.normal(0.0, 0.02, n)) + rng.uniform(0, 2 * np.pi)
    grade = 0.03 * np.sin(np.cumsum(speed) / rng.uniform(300.0, 900.0))
    return speed, heading, grade


def synthetic_vehicle_day(
    seed=0,
    *,
    day_s: float = 86_400.0,
    trip_s=(900, 2700),
    gap_s=(300, 1800),
    noise_m: float = 1.5,
    cruise_mps: float = 6.0,
    origin_deg=(-23.0, 120.0),
    name: str = "",
) -> Trace:
    """One vehicle-day of 1 Hz GNSS positions: trips separated by logger-off gaps.

    Parameters
    ----------
    seed : int or numpy.random.Generator
        Random seed (the same seed gives the same day).
    day_s : float
        Length of the day [s]; trips are laid end to end with gaps until it is full.
    trip_s : (int, int)
        Range of trip durations [s].
    gap_s : (int, int)
        Range of the gaps between trips, no rows logged [s].
    noise_m : float
        White positioning noise, std per axis [m] (>= 0).
    cruise_mps : float
        Typical cruise speed [m/s].
    origin_deg : (float, float)
        Latitude and longitude of the depot [deg].
    name : str
        Name of the trace.

    Returns
    -------
    Trace
        Times [s] from 0, positions [deg], elevation [m].
    """
    rng = _rng(seed)
    if not np.isfinite(noise_m) or noise_m < 0:
        raise ValueError(f"noise_m must be >= 0 [m], got {noise_m!r}")
    times, east, north, up = [], [], [], []
    t0, x0, y0, z0 = 0.0, 0.0, 0.0, 300.0
    while True:
        n = int(rng.integers(trip_s[0], trip_s[1] + 1))
        if t0 + n > day_s:
            break
        v, h, g = synthetic_trip(n, rng, cruise_mps=cruise_mps)
        x = x0 + np.cumsum(v * np.cos(h))
        y = y0 + np.cumsum(v * np.sin(h))
        z = z0 + np.cumsum(v * g)
        times.append(t0 + np.arange(n, dtype=float))
        east.append(x)
        north.append(y)
        up.append(z)
        x0, y0, z0 = x[-1], y[-1], z[-1]
        t0 += n + float(rng.integers(gap_s[0], gap_s[1] + 1))
    if not times:
        raise ValueError(f"day_s={day_s!r} holds no trip of {trip_s[0]} s or more")
    t = np.concatenate(times)
    e = np.concatenate(east) + rng.normal(0.0, noise_m, t.size)
    nn = np.concatenate(north) + rng.normal(0.0, noise_m, t.size)
    lat0, lon0 = origin_deg
    lat = lat0 + np.degrees(nn / EARTH_RADIUS_M)
    lon = lon0 + np.degrees(e / (EARTH_RADIUS_M * np.cos(np.radians(lat0))))
    return Trace(time_s=t, lat_deg=lat, lon_deg=lon, elevation_m=np.concatenate(up), name=name)
