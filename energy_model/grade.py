"""Road grade along a path from elevation samples (``sin(theta) = dz/ds``)."""

from __future__ import annotations

import numpy as np

__all__ = ["grade_from_elevation"]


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
