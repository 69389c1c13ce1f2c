"""Positioning noise estimated from the trace itself, and the queue size it implies.

GNSS error is strongly correlated in time: most of its variance (the total standard deviation
of Table 5.3) is a slow wander that a backward difference over a few samples barely sees.
Algorithm 1 fed with that total standard deviation therefore picks a queue far longer than
needed, and a long queue lags when the speed changes.

Model of the error over short windows (window << correlation time)::

    e_k = w_k + r_k,    w_k ~ N(0, sigma_w^2) i.i.d. (white part),
    r_k - r_{k-1} ~ N(0, q * dt)                  (slow part, locally a random walk)

A first-order Gauss-Markov process of std ``sigma_c`` and time constant ``tau`` has, over
windows much shorter than ``tau``, ``q = 2 sigma_c^2 / tau``.

Estimator: least-squares straight lines are fitted to every window of ``w`` consecutive
samples (w = 3 .. max_window); the mean residual sum of squares has expectation

    E[RSS_w] = sigma_w^2 * (w - 2) + q * dt * tr(M_w C_w)

with ``M_w = I - H_w`` the residual projector of the line fit (the ``(w - 2)`` is the bias
factor of the residual variance: two parameters are fitted) and ``C_w[i, j] = min(i, j)``
the random-walk covariance. ``(sigma_w^2, q)`` follow by non-negative least squares across
window lengths. A straight line absorbs the motion itself, so the vehicle's own acceleration
only enters through the curvature over a window of at most ``max_window`` samples.

The variance of the velocity estimate with queue ``Q`` (Eq. 3.37 weights ``Phi``) is then

    Var[v_hat] = (sigma_w^2 * Phi^T Phi + q * dt * sum_k S_k^2) / dt^2,
    S_k = sum_{i >= k} Phi_i   (since Phi^T C Phi = sum_k S_k^2 for C = min(i, j)),

and :func:`auto_queue_size` picks the smallest Q whose predicted variance meets the target,
as Algorithm 1 does with the i.i.d. formula.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .velocity import optimal_weights, weights_variance_factor


def _positions_matrix(positions) -> np.ndarray:
    try:
        x = np.asarray(positions, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"positions must be numeric: {exc}") from None
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2:
        raise ValueError(f"positions must have shape (n,) or (n, d), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("positions contains NaN or infinite values")
    return x


def _check_dt(dt) -> float:
    try:
        dt = float(dt)
    except (TypeError, ValueError):
        raise ValueError(f"dt must be a finite positive number, got {dt!r}") from None
    if not np.isfinite(dt) or dt <= 0:
        raise ValueError(f"dt must be a finite positive number, got {dt!r}")
    return dt


def _window_rss(x: np.ndarray, w: int) -> float:
    """Mean residual sum of squares of straight-line fits over all windows of ``w`` samples,
    averaged over windows and columns [m^2]."""
    win = np.lib.stride_tricks.sliding_window_view(x, w, axis=0)  # (n-w+1, d, w)
    t = np.arange(w, dtype=float) - (w - 1) / 2.0
    c = win - win.mean(axis=-1, keepdims=True)
    sxx = float(t @ t)
    rss = np.einsum("...i,...i->...", c, c) - (c @ t) ** 2 / sxx
    return float(rss.mean())


def _rw_residual_trace(w: int) -> float:
    """``tr(M_w C_w)``: expected RSS of a line fit to a unit random walk over ``w`` samples."""
    i = np.arange(1, w + 1, dtype=float)
    C = np.minimum.outer(i, i)
    X = np.column_stack([np.ones(w), i])
    H = X @ np.linalg.solve(X.T @ X, X.T)
    return float(np.trace((np.eye(w) - H) @ C))


def _rw_weights_factor(Q: int) -> float:
    """``Phi^T C Phi`` with ``C = min(i, j)``: ``sum_m S_m^2`` of the tail sums [-].

    With ``Phi_k = c (Q/2 - k)``, ``c = 12 / (Q(Q+1)(Q+2))``, the tail sums are
    ``S_m = -(c/2) m (Q + 1 - m)`` and ``sum_m m^2 (N - m)^2 = N (N^4 - 1) / 30`` with
    ``N = Q + 1``, so ``sum_m S_m^2 = c^2 N (N^4 - 1) / 120`` (about ``6 / (5 Q)`` for large Q).
    """
    q = float(Q)
    c = 12.0 / (q * (q + 1.0) * (q + 2.0))
    n = q + 1.0
    return c * c * n * (n**4 - 1.0) / 120.0


def _rw_weights_factor_sum(Q: int) -> float:
    """The same as :func:`_rw_weights_factor`, summed from the weights (for checking)."""
    phi = optimal_weights(Q)
    tails = np.cumsum(phi[::-1])[::-1]
    return float(tails @ tails)


@dataclass(frozen=True)
class PositionNoise:
    """Positioning noise estimated from a trace (see the module docstring).

    Parameters
    ----------
    sigma_white_m : float
        Std of the white (sample-to-sample independent) error [m].
    random_walk_m2ps : float
        Diffusion rate ``q`` of the slowly varying error, ``Var[r_k - r_{k-1}] = q dt``
        [m^2/s]; ``2 sigma_c^2 / tau`` for a Gauss-Markov error.
    sigma_detrended_m : float
        Std of the residuals about one straight line over the whole trace [m]: what a total
        standard deviation would report (true motion assumed straight and steady).
    dt_s : float
        Sampling interval [s].
    n_samples : int
        Samples used.
    max_window : int
        Longest line-fit window used [samples].
    random_walk_se_m2ps : float
        Standard error of ``random_walk_m2ps`` from its spread over contiguous blocks of the
        trace (NaN for short traces) [m^2/s]; a rate below three standard errors is reported as
        0 (not resolved).
    """

    sigma_white_m: float
    random_walk_m2ps: float
    sigma_detrended_m: float
    dt_s: float
    n_samples: int
    max_window: int
    random_walk_se_m2ps: float = float("nan")

    def velocity_variance(self, Q: int) -> float:
        """Predicted variance of the velocity estimate with queue ``Q`` [(m/s)^2].

        ``(sigma_w^2 Phi^T Phi + q dt sum_k S_k^2) / dt^2`` (module docstring).
        """
        dt = self.dt_s
        white = self.sigma_white_m**2 * weights_variance_factor(Q)
        slow = self.random_walk_m2ps * dt * _rw_weights_factor(Q)
        return (white + slow) / (dt * dt)

    @property
    def sigma_equivalent_m(self) -> float:
        """The i.i.d. std that Algorithm 1 would need to reproduce the two-point variance [m]."""
        return float(np.sqrt(self.velocity_variance(1) * self.dt_s**2 / 2.0))


def _fit_parts(x: np.ndarray, ws: np.ndarray, design: np.ndarray):
    """Non-negative least squares of the mean window RSS on the white and random-walk terms;
    returns ``(sigma_w^2, q dt)`` (``q dt = 0`` when ``design`` has one column)."""
    from scipy.optimize import nnls

    rss = np.array([_window_rss(x, int(w)) for w in ws])
    # relative weighting: each window's equation scaled by its white-noise term
    scale = 1.0 / (ws - 2.0)
    coef, _ = nnls(design * scale[:, None], rss * scale)
    return float(coef[0]), float(coef[1]) if coef.size > 1 else 0.0


def estimate_position_noise(positions, dt, *, max_window: int = 12) -> PositionNoise:
    """Estimate the positioning noise that matters for differencing, from the trace alone.

    Parameters
    ----------
    positions : array_like
        Positions, shape ``(n,)`` or ``(n, d)`` (each column one axis; the noise is pooled
        over axes) [m].
    dt : float
        Sampling interval [s].
    max_window : int
        Longest line-fit window [samples], at least 4.

    Returns
    -------
    PositionNoise
        White std, random-walk rate, detrended total std.
    """
    x = _positions_matrix(positions)
    dt = _check_dt(dt)
    if isinstance(max_window, bool) or not isinstance(max_window, (int, np.integer)):
        raise ValueError(f"max_window must be an integer >= 4, got {max_window!r}")
    if max_window < 4:
        raise ValueError(f"max_window must be an integer >= 4, got {max_window!r}")
    n = x.shape[0]
    wmax = int(min(max_window, n // 3))
    if wmax < 4:
        raise ValueError(f"positions needs at least 12 samples to estimate the noise, got {n}")
    ws = np.arange(3, wmax + 1)
    design = np.column_stack([ws - 2.0, [_rw_residual_trace(int(w)) for w in ws]])
    var_white, step_var = _fit_parts(x, ws, design)
    # Significance of the slow part: spread of the estimate over contiguous blocks. Under a
    # strong white part a small random-walk rate is not resolved, and a spurious one would
    # dominate the predicted variance of long queues; below 3 standard errors it is set to 0
    # (on i.i.d. noise of 4 m std, 474 samples: a spurious rate in 0.5 % of traces; on
    # Gauss-Markov errors of Table 5.3 size, the rate is kept in 99-100 % of traces).
    n_blocks = min(8, n // (3 * wmax))
    step_se = float("nan")
    if n_blocks >= 4:
        size = n // n_blocks
        blocks = [_fit_parts(x[k * size : (k + 1) * size], ws, design)[1] for k in range(n_blocks)]
        step_se = float(np.std(blocks, ddof=1) / np.sqrt(n_blocks))
        if step_var < 3.0 * step_se:
            step_var = 0.0
            var_white = _fit_parts(x, ws, design[:, :1])[0]
    t = np.arange(n, dtype=float)
    tc = t - t.mean()
    xc = x - x.mean(axis=0)
    slope = (tc @ xc) / (tc @ tc)
    resid = xc - np.outer(tc, slope)
    sigma_det = float(np.sqrt(np.mean(resid**2) * n / max(n - 2, 1)))
    return PositionNoise(
        sigma_white_m=float(np.sqrt(var_white)),
        random_walk_m2ps=step_var / dt,
        sigma_detrended_m=sigma_det,
        random_walk_se_m2ps=step_se / dt,
        dt_s=dt,
        n_samples=n,
        max_window=wmax,
    )


def auto_queue_size(
    positions, dt, target_velocity_variance=1.0, *, max_window: int = 12, strict: bool = True
):
    """Choose the queue size from the noise estimated on the trace (Algorithm 1, generalised).

    The smallest ``Q`` with ``PositionNoise.velocity_variance(Q) <= target`` (the white part
    falls as ``Q^-3``, the slow part only as ``Q^-1``).

    Parameters
    ----------
    positions : array_like
        Positions, shape ``(n,)`` or ``(n, d)`` [m].
    dt : float
        Sampling interval [s].
    target_velocity_variance : float
        Largest admissible variance of the velocity estimate [(m/s)^2].
    max_window : int
        Longest line-fit window of the noise estimate [samples].
    strict : bool
        When no ``Q < n`` meets the target: raise ``ValueError`` (True) or return
        ``Q = n - 1``, the lowest variance the trace allows (False; check
        ``noise.velocity_variance(Q)`` against the target).

    Returns
    -------
    Q : int
        Queue size [-], at most ``n - 1``.
    noise : PositionNoise
        The noise estimate used.
    """
    target = float(target_velocity_variance)
    if not np.isfinite(target) or target <= 0:
        raise ValueError(
            f"target_velocity_variance must be a finite positive number, got "
            f"{target_velocity_variance!r}"
        )
    noise = estimate_position_noise(positions, dt, max_window=max_window)
    n = noise.n_samples
    # both terms of the predicted variance decrease with Q: bisection for the smallest Q
    if noise.velocity_variance(n - 1) <= target:
        lo, hi = 1, n - 1
        while lo < hi:
            mid = (lo + hi) // 2
            if noise.velocity_variance(mid) <= target:
                hi = mid
            else:
                lo = mid + 1
        return lo, noise
    if not strict:
        return n - 1, noise
    raise ValueError(
        f"target_velocity_variance={target} cannot be met with {n} samples "
        f"(variance {noise.velocity_variance(n - 1):.3g} (m/s)^2 at Q={n - 1})"
    )
