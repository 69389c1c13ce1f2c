"""GNSS preprocessing: local East-North-Up coordinates, trimming, resampling, principal axis.

The experimental pipeline of the thesis (chapter 4.4):

1. drop the acceleration and deceleration stages (:func:`trim_stages`),
2. geodetic latitude/longitude/height -> local ENU with the first fix as origin
   (:func:`geodetic_to_enu`, pyproj),
3. synchronise the streams to the slowest rate (:func:`resample`, :func:`synchronise`),
4. reduce to one dimension by projecting onto the first principal component
   (:func:`project_principal`).

For paths that turn, velocity is estimated per ENU axis (:func:`planar_velocity`) and the
ground speed is the norm of that vector, corrected for the bias that noise gives the norm
(:func:`ground_speed`).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

# WGS84 ellipsoid (used only to describe the frame; pyproj does the geodesy).
WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563


# --------------------------------------------------------------------------- validation


def _as_finite(name: str, values, ndim: tuple[int, ...] = (1,)) -> np.ndarray:
    try:
        arr = np.asarray(values, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be numeric: {exc}") from None
    if arr.ndim not in ndim:
        raise ValueError(
            f"{name} must have {' or '.join(map(str, ndim))} dimension(s), got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return arr


def _check_times(name: str, time_s) -> np.ndarray:
    t = _as_finite(name, time_s)
    if t.size < 2:
        raise ValueError(f"{name} needs at least 2 samples, got {t.size}")
    if np.any(np.diff(t) <= 0):
        raise ValueError(f"{name} must be strictly increasing (unsorted or repeated timestamps)")
    return t


def _check_latlon(lat, lon):
    lat = _as_finite("lat_deg", lat, ndim=(0, 1))
    lon = _as_finite("lon_deg", lon, ndim=(0, 1))
    if np.any(np.abs(lat) > 90.0):
        raise ValueError("lat_deg must be within [-90, 90] degrees")
    if np.any(np.abs(lon) > 180.0):
        raise ValueError("lon_deg must be within [-180, 180] degrees")
    if lat.shape != lon.shape:
        raise ValueError(
            f"lat_deg and lon_deg must have the same shape, got {lat.shape} and {lon.shape}"
        )
    return lat, lon


# --------------------------------------------------------------------------- ENU


@lru_cache(maxsize=1)
def _geodetic_to_ecef():
    from pyproj import Transformer

    # EPSG:4979 WGS84 geographic 3D (lon, lat, ellipsoidal height with always_xy)
    # -> EPSG:4978 WGS84 geocentric (ECEF).
    return Transformer.from_crs("EPSG:4979", "EPSG:4978", always_xy=True)


def _rotation(lat0_deg: float, lon0_deg: float) -> np.ndarray:
    """Rows are the unit vectors east, north, up at the origin, in ECEF."""
    phi, lam = np.radians(lat0_deg), np.radians(lon0_deg)
    sp, cp, sl, cl = np.sin(phi), np.cos(phi), np.sin(lam), np.cos(lam)
    return np.array(
        [
            [-sl, cl, 0.0],
            [-sp * cl, -sp * sl, cp],
            [cp * cl, cp * sl, sp],
        ]
    )


def _origin_tuple(origin, lat, lon, h):
    if origin is None:
        return float(lat.flat[0]), float(lon.flat[0]), float(h.flat[0])
    try:
        vals = [float(x) for x in origin]
    except TypeError:
        raise ValueError("origin must be a (lat_deg, lon_deg[, height_m]) sequence") from None
    if len(vals) not in (2, 3):
        raise ValueError("origin must be a (lat_deg, lon_deg[, height_m]) sequence")
    if len(vals) == 2:
        vals.append(0.0)
    if not all(np.isfinite(vals)):
        raise ValueError("origin contains NaN or infinite values")
    if abs(vals[0]) > 90.0:
        raise ValueError("origin latitude must be within [-90, 90] degrees")
    if abs(vals[1]) > 180.0:
        raise ValueError("origin longitude must be within [-180, 180] degrees")
    return tuple(vals)


def geodetic_to_enu(lat_deg, lon_deg, height_m=None, *, origin=None):
    """Geodetic WGS84 coordinates to local East-North-Up (local tangent plane).

    ``x_ecef = T(lat, lon, h)`` (pyproj, EPSG:4979 -> EPSG:4978), then
    ``[e, n, u] = R(lat0, lon0) (x_ecef - x0_ecef)`` with the rows of ``R`` the east, north
    and up unit vectors at the origin.

    Parameters
    ----------
    lat_deg, lon_deg : array_like
        Geodetic latitude and longitude [deg], same shape (scalar or 1-D).
    height_m : array_like, optional
        Ellipsoidal height [m]; 0 when omitted.
    origin : sequence, optional
        ``(lat_deg, lon_deg[, height_m])`` of the ENU origin; by default the first fix.

    Returns
    -------
    east_m, north_m, up_m : numpy.ndarray
        Local coordinates [m], same shape as ``lat_deg``.
    """
    lat, lon = _check_latlon(lat_deg, lon_deg)
    if height_m is None:
        h = np.zeros_like(lat)
    else:
        h = _as_finite("height_m", height_m, ndim=(0, 1))
        if h.shape != lat.shape:
            raise ValueError(f"height_m must have the shape of lat_deg {lat.shape}, got {h.shape}")
    if lat.size == 0:
        raise ValueError("lat_deg is empty")
    lat0, lon0, h0 = _origin_tuple(origin, lat, lon, h)
    tr = _geodetic_to_ecef()
    x, y, z = tr.transform(lon, lat, h)
    x0, y0, z0 = tr.transform(lon0, lat0, h0)
    d = np.stack([np.asarray(x) - x0, np.asarray(y) - y0, np.asarray(z) - z0])
    enu = np.tensordot(_rotation(lat0, lon0), d, axes=1)
    return enu[0], enu[1], enu[2]


def enu_to_geodetic(east_m, north_m, up_m=None, *, origin):
    """Local East-North-Up back to geodetic WGS84 (inverse of :func:`geodetic_to_enu`).

    Parameters
    ----------
    east_m, north_m : array_like
        Local coordinates [m].
    up_m : array_like, optional
        Up coordinate [m]; 0 when omitted.
    origin : sequence
        ``(lat_deg, lon_deg[, height_m])`` of the ENU origin.

    Returns
    -------
    lat_deg, lon_deg, height_m : numpy.ndarray
        Geodetic coordinates [deg, deg, m].
    """
    e = _as_finite("east_m", east_m, ndim=(0, 1))
    n = _as_finite("north_m", north_m, ndim=(0, 1))
    u = np.zeros_like(e) if up_m is None else _as_finite("up_m", up_m, ndim=(0, 1))
    if not (e.shape == n.shape == u.shape):
        raise ValueError("east_m, north_m and up_m must have the same shape")
    lat0, lon0, h0 = _origin_tuple(origin, None, None, None)
    tr = _geodetic_to_ecef()
    x0, y0, z0 = tr.transform(lon0, lat0, h0)
    d = np.tensordot(_rotation(lat0, lon0).T, np.stack([e, n, u]), axes=1)
    lon, lat, h = tr.transform(d[0] + x0, d[1] + y0, d[2] + z0, direction="INVERSE")
    return np.asarray(lat), np.asarray(lon), np.asarray(h)


# --------------------------------------------------------------------------- trimming


def trim_stages(reference_speed_mps, threshold_mps=0.4) -> slice:
    """Drop the acceleration and deceleration stages of a trial (thesis chapter 4.4, step 1).

    The first and the last segments where the reference speed is below the threshold are
    discarded; what lies between the first and the last sample at or above the threshold is
    kept (slow samples inside the run are kept).

    Parameters
    ----------
    reference_speed_mps : array_like
        Reference speed, 1-D [m/s].
    threshold_mps : float
        Speed below which the leading and trailing samples are dropped [m/s].

    Returns
    -------
    slice
        ``slice(start, stop)`` of the samples kept.
    """
    v = _as_finite("reference_speed_mps", reference_speed_mps)
    thr = float(threshold_mps)
    if not np.isfinite(thr) or thr < 0:
        raise ValueError(
            f"threshold_mps must be a finite non-negative number, got {threshold_mps!r}"
        )
    fast = np.flatnonzero(v >= thr)
    if fast.size == 0:
        raise ValueError(
            f"reference_speed_mps never reaches threshold_mps={thr}: nothing is left after trimming"
        )
    return slice(int(fast[0]), int(fast[-1]) + 1)


# --------------------------------------------------------------------------- resampling


def resample(time_s, values, new_time_s) -> np.ndarray:
    """Linear interpolation of a stream onto new sample times.

    Parameters
    ----------
    time_s : array_like
        Sample times, strictly increasing [s].
    values : array_like
        Samples, shape ``(n,)`` or ``(n, d)`` [any unit].
    new_time_s : array_like
        Times to interpolate at, within ``[time_s[0], time_s[-1]]`` [s].

    Returns
    -------
    numpy.ndarray
        Values at ``new_time_s``, shape ``(m,)`` or ``(m, d)``.
    """
    t = _check_times("time_s", time_s)
    x = _as_finite("values", values, ndim=(1, 2))
    if x.shape[0] != t.size:
        raise ValueError(f"values must have {t.size} rows (one per time_s), got {x.shape[0]}")
    tn = _as_finite("new_time_s", new_time_s)
    if tn.size and (tn.min() < t[0] - 1e-9 or tn.max() > t[-1] + 1e-9):
        raise ValueError(
            f"new_time_s must lie within [{t[0]}, {t[-1]}] s of time_s (no extrapolation)"
        )
    if x.ndim == 1:
        return np.interp(tn, t, x)
    return np.column_stack([np.interp(tn, t, x[:, j]) for j in range(x.shape[1])])


def synchronise(streams: dict):
    """Resample several streams onto the sample times of the slowest one.

    The slowest stream (largest median sample interval) keeps its own samples that lie in
    the time span common to all streams; the others are linearly interpolated there.

    Parameters
    ----------
    streams : dict of str to (time_s, values)
        Each stream's sample times [s] (strictly increasing) and values ``(n,)`` or
        ``(n, d)``.

    Returns
    -------
    time_s : numpy.ndarray
        Common sample times [s].
    values : dict of str to numpy.ndarray
        Every stream resampled at ``time_s``.
    """
    if not isinstance(streams, dict) or not streams:
        raise ValueError("streams must be a non-empty dict of name -> (time_s, values)")
    checked = {}
    for name, item in streams.items():
        try:
            t, x = item
        except (TypeError, ValueError):
            raise ValueError(f"streams[{name!r}] must be a (time_s, values) pair") from None
        checked[name] = (_check_times(f"streams[{name!r}] time_s", t), x)
    slowest = max(checked, key=lambda k: float(np.median(np.diff(checked[k][0]))))
    lo = max(t[0] for t, _ in checked.values())
    hi = min(t[-1] for t, _ in checked.values())
    if hi <= lo:
        raise ValueError("streams do not overlap in time")
    t_ref = checked[slowest][0]
    t_new = t_ref[(t_ref >= lo) & (t_ref <= hi)]
    if t_new.size < 2:
        raise ValueError("streams overlap in fewer than 2 samples of the slowest stream")
    out = {name: resample(t, x, t_new) for name, (t, x) in checked.items()}
    return t_new, out


# --------------------------------------------------------------------------- principal axis


def principal_direction(positions) -> np.ndarray:
    """Unit vector of the first principal component of a point cloud, pointing along motion.

    Parameters
    ----------
    positions : array_like
        Positions, shape ``(n, d)`` [m].

    Returns
    -------
    numpy.ndarray
        Unit direction, shape ``(d,)``, with ``(x[-1] - x[0]) . u >= 0``.
    """
    x = _as_finite("positions", positions, ndim=(2,))
    if x.shape[0] < 2:
        raise ValueError(f"positions needs at least 2 samples, got {x.shape[0]}")
    c = x - x.mean(axis=0)
    _, _, vt = np.linalg.svd(c, full_matrices=False)
    u = vt[0]
    if (x[-1] - x[0]) @ u < 0:
        u = -u
    return u


def project_principal(positions) -> np.ndarray:
    """Projection onto the first principal component (thesis chapter 4.4, step 4).

    ``s_k = (x_k - x_0) . u`` with ``u`` from :func:`principal_direction`, so the motion is
    positive and the first sample is 0.

    Parameters
    ----------
    positions : array_like
        Positions, shape ``(n, d)`` [m].

    Returns
    -------
    numpy.ndarray
        One-dimensional coordinate along the direction of motion, shape ``(n,)`` [m].
    """
    x = _as_finite("positions", positions, ndim=(2,))
    u = principal_direction(x)
    return (x - x[0]) @ u


# --------------------------------------------------------------------------- turning paths


def planar_velocity(positions_en, dt, Q):
    """Per-axis velocity of a planar path with the optimal weights (Eq. 3.37 on each axis).

    Parameters
    ----------
    positions_en : array_like
        East and north positions, shape ``(n, 2)`` [m].
    dt : float
        Sampling interval [s].
    Q : int
        Queue size [-].

    Returns
    -------
    velocity_east, velocity_north : numpy.ndarray
        Velocity components [m/s], shape ``(n,)`` each.
    """
    from .velocity import velocity_series

    x = _as_finite("positions_en", positions_en, ndim=(2,))
    if x.shape[1] != 2:
        raise ValueError(f"positions_en must have 2 columns (east, north), got {x.shape[1]}")
    v = velocity_series(x, dt, Q)
    return v[:, 0], v[:, 1]


def ground_speed(velocity_east, velocity_north, sigma_v=None, *, method="mean"):
    """Speed over ground from noisy velocity components, with the noise bias of the norm removed.

    With independent Gaussian errors of std ``sigma_v`` on each component, the norm
    ``R = |v_hat|`` is Rice distributed: ``E[R^2] = |v|^2 + 2 sigma_v^2`` and, for
    ``|v| >> sigma_v``, ``E[R] ~ |v| + sigma_v^2 / (2|v|)``. Corrections:

    - ``method="mean"``: ``sqrt(max(R^2 - sigma_v^2, 0))``. Expanding to second order in the
      noise, ``E = |v| + O(sigma_v^4/|v|^3)``: unbiased for the speed itself, and its error is
      close to the along-track component of the noise, Gaussian of std ``sigma_v`` (what the
      unbiased power estimator assumes).
    - ``method="square"``: ``sqrt(max(R^2 - 2 sigma_v^2, 0))``, whose square is unbiased for
      ``|v|^2`` (before clipping).

    Parameters
    ----------
    velocity_east, velocity_north : array_like
        Velocity components [m/s], same shape.
    sigma_v : float, optional
        Std of the error of each component [m/s]; no correction when omitted or 0.
    method : {"mean", "square"}
        Which moment the correction makes unbiased.

    Returns
    -------
    numpy.ndarray
        Ground speed [m/s], non-negative, same shape as the inputs.
    """
    ve = _as_finite("velocity_east", velocity_east, ndim=(0, 1))
    vn = _as_finite("velocity_north", velocity_north, ndim=(0, 1))
    if ve.shape != vn.shape:
        raise ValueError("velocity_east and velocity_north must have the same shape")
    r2 = ve * ve + vn * vn
    if sigma_v is None:
        return np.sqrt(r2)
    s = float(sigma_v)
    if not np.isfinite(s) or s < 0:
        raise ValueError(f"sigma_v must be a finite non-negative number, got {sigma_v!r}")
    if method == "mean":
        k = 1.0
    elif method == "square":
        k = 2.0
    else:
        raise ValueError(f"method must be 'mean' or 'square', got {method!r}")
    return np.sqrt(np.maximum(r2 - k * s * s, 0.0))
