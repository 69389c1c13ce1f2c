"""The one trace type every reader produces: times in seconds, positions in degrees."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Trace:
    """A GNSS trace, optionally with on-board channels.

    Parameters
    ----------
    time_s : numpy.ndarray
        Sample times, strictly increasing [s].
    lat_deg, lon_deg : numpy.ndarray
        Geodetic latitude and longitude (WGS84) [deg].
    elevation_m : numpy.ndarray or None
        Height [m], if known.
    channels : dict of str to numpy.ndarray
        Further per-sample channels named with their unit (``speed_mps``, ``power_w``,
        ``voltage_v``, ``current_a``, ``gnss_new``), same length as ``time_s``.
    name : str
        Identifier of the trace (trip id or file name).
    """

    time_s: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    elevation_m: np.ndarray | None = None
    channels: dict = field(default_factory=dict)
    name: str = ""

    def __post_init__(self) -> None:
        t = np.asarray(self.time_s, dtype=float)
        lat = np.asarray(self.lat_deg, dtype=float)
        lon = np.asarray(self.lon_deg, dtype=float)
        n = t.shape[0] if t.ndim == 1 else -1
        if t.ndim != 1:
            raise ValueError("time_s must be one-dimensional")
        for label, arr in (("lat_deg", lat), ("lon_deg", lon)):
            if arr.shape != (n,):
                raise ValueError(f"{label} must have the same length as time_s ({n})")
        if not np.all(np.isfinite(t)):
            raise ValueError("time_s contains NaN or infinite values")
        if n > 1 and np.any(np.diff(t) <= 0):
            raise ValueError("time_s must be strictly increasing (unsorted or repeated timestamps)")
        if not np.all(np.isfinite(lat)) or np.any(np.abs(lat) > 90):
            raise ValueError("lat_deg must be finite and within [-90, 90]")
        if not np.all(np.isfinite(lon)) or np.any(np.abs(lon) > 180):
            raise ValueError("lon_deg must be finite and within [-180, 180]")
        object.__setattr__(self, "time_s", t)
        object.__setattr__(self, "lat_deg", lat)
        object.__setattr__(self, "lon_deg", lon)
        if self.elevation_m is not None:
            z = np.asarray(self.elevation_m, dtype=float)
            if z.shape != (n,):
                raise ValueError(f"elevation_m must have the same length as time_s ({n})")
            if not np.all(np.isfinite(z)):
                raise ValueError("elevation_m contains NaN or infinite values")
            object.__setattr__(self, "elevation_m", z)
        chans = {}
        for key, values in dict(self.channels).items():
            arr = np.asarray(values, dtype=float)
            if arr.shape != (n,):
                raise ValueError(f"channel {key!r} must have the same length as time_s ({n})")
            chans[key] = arr
        object.__setattr__(self, "channels", chans)

    def __len__(self) -> int:
        return int(self.time_s.shape[0])
