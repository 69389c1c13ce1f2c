"""Acceleration from a queue of position samples: the minimum-variance second-derivative filter.

The velocity estimate of the thesis (Eq. 3.17-3.37) weights a queue of positions so that the
result is exact on straight lines and has the least variance under i.i.d. position error.
The same idea gives acceleration. With the queue ``X = [x_k, x_{k-1}, ..., x_{k-Q}]`` (newest
first, spacing ``dt``, sample age ``j = 0..Q``), the estimate is

    ah = w^T X / dt^2,

and ``w`` solves the convex QP

    minimise   w^T w
    subject to sum_j w_j = 0,   sum_j w_j j = 0,   sum_j w_j j^2 = 2,

i.e. ``C w = b`` with the ``3 x (Q+1)`` matrix ``C`` of rows ``1, j, j^2`` and ``b = (0, 0, 2)``.
The constraints make ``ah`` exact for every quadratic motion ``x(t) = x0 + v t + a t^2 / 2``:
with ``t = -j dt``, ``w^T X = x0 sum w - v dt sum w j + (a dt^2 / 2) sum w j^2 = a dt^2``.
Under i.i.d. position error of standard deviation ``sx``, ``Var[ah] = sx^2 w^T w / dt^4``, so
minimising ``w^T w`` minimises the variance.

Closed form
-----------
The KKT conditions, ``2 w = C^T lambda`` and ``C w = b``, give the minimum-norm solution
``w = C^T (C C^T)^{-1} b``. This is the second derivative of the least-squares parabola through
the queue: fitting ``x_j ~ b0 + b1 j + b2 j^2`` gives ``(b0, b1, b2) = (C C^T)^{-1} C X`` and
``2 b2 = b^T (C C^T)^{-1} C X = w^T X``. Written with the centred age ``u_j = j - Q/2`` and the
discrete orthogonal polynomial of degree two on ``Q+1`` points, ``p(u) = u^2 - Q(Q+2)/12``
(orthogonal to 1 and to ``u``, and ``sum p u^2 = sum p^2``), ``w = 2 p / sum p^2``; with
``sum_j p(u_j)^2 = (Q-1) Q (Q+1) (Q+2) (Q+3) / 180``:

    w_j = 360 * ((j - Q/2)^2 - Q(Q+2)/12) / ((Q-1) Q (Q+1) (Q+2) (Q+3)),   j = 0..Q,
    w^T w = 720 / ((Q-1) Q (Q+1) (Q+2) (Q+3)).

``Q = 2`` gives the central second difference ``[1, -2, 1]`` with ``w^T w = 6``. ``Q >= 2`` is
needed (three samples determine a parabola).

Time the estimate refers to
---------------------------
The weights are symmetric, ``w_j = w_{Q-j}``. For a cubic motion, whose acceleration varies
linearly, ``ah`` equals the true acceleration at age ``Q/2`` exactly (the ``j^3`` moment gives
``sum w j^3 = 6 (Q/2)``, hence ``ah = a(t_k - (Q/2) dt)``). The estimate therefore refers to the
**centre of the queue**, ``t_k - Q dt / 2``: a causal estimate at ``t_k`` lags the motion by
``Q dt / 2``, the same lag as the velocity weights Phi (whose least-squares slope also refers to
the queue centre). Compare it with a reference at ``t_k - Q dt / 2``, or shift it by ``Q/2``
samples, to undo the lag.
"""

from __future__ import annotations

import math

import numpy as np

from .velocity import check_dt, check_positions

__all__ = [
    "acceleration_weights",
    "acceleration_weights_kkt",
    "acceleration_weights_qp",
    "acceleration_variance_factor",
    "acceleration_std",
    "acceleration_series",
    "acceleration_series_times",
]


def check_queue(Q) -> int:
    if isinstance(Q, bool) or not isinstance(Q, (int, np.integer)):
        raise ValueError(f"Q must be an integer >= 2, got {Q!r}")
    if Q < 2:
        raise ValueError(f"Q must be an integer >= 2 (a parabola needs 3 samples), got {Q!r}")
    return int(Q)


def _constraints(Q: int) -> tuple[np.ndarray, np.ndarray]:
    j = np.arange(Q + 1, dtype=float)
    C = np.vstack([np.ones_like(j), j, j * j])
    b = np.array([0.0, 0.0, 2.0])
    return C, b


def acceleration_weights(Q: int) -> np.ndarray:
    """Minimum-variance second-derivative weights, closed form.

    ``w_j = 360 ((j - Q/2)^2 - Q(Q+2)/12) / ((Q-1)Q(Q+1)(Q+2)(Q+3))``, ``j = 0..Q`` (sample
    age, newest first); the least-squares parabola's second derivative (module docstring).

    Parameters
    ----------
    Q : int
        Queue size, ``Q >= 2``: the estimate uses ``Q + 1`` samples [-].

    Returns
    -------
    numpy.ndarray
        Weights, shape ``(Q+1,)``, newest sample first; ``ah = w @ X / dt^2`` refers to the
        queue centre, ``Q dt / 2`` before the newest sample [-].
    """
    Q = check_queue(Q)
    j = np.arange(Q + 1, dtype=float)
    u = j - Q / 2.0
    den = (Q - 1.0) * Q * (Q + 1.0) * (Q + 2.0) * (Q + 3.0)
    return 360.0 * (u * u - Q * (Q + 2.0) / 12.0) / den


def acceleration_weights_kkt(Q: int) -> np.ndarray:
    """The same weights from the KKT system of ``min w^T w`` s.t. ``C w = b``.

    Solves::

        [ 2 I  C^T ] [ w      ]   [ 0 ]
        [ C    0   ] [ lambda ] = [ b ]

    with ``C`` the rows ``1, j, j^2`` (``j = 0..Q``) and ``b = (0, 0, 2)``. The rows of ``C``
    are rescaled to ``1, j/Q, (j/Q)^2`` (with ``b`` scaled alike; the feasible set is the
    same) so that the system stays well conditioned for large ``Q``.

    Parameters
    ----------
    Q : int
        Queue size, ``Q >= 2`` [-].

    Returns
    -------
    numpy.ndarray
        Weights, shape ``(Q+1,)``, newest sample first [-].
    """
    Q = check_queue(Q)
    C, b = _constraints(Q)
    scale = np.array([1.0, 1.0 / Q, 1.0 / Q**2])
    C = C * scale[:, None]
    b = b * scale
    n = Q + 1
    K = np.zeros((n + 3, n + 3))
    K[:n, :n] = 2.0 * np.eye(n)
    K[:n, n:] = C.T
    K[n:, :n] = C
    rhs = np.concatenate([np.zeros(n), b])
    sol = np.linalg.solve(K, rhs)
    return sol[:n]


def acceleration_weights_qp(Q: int, *, tolerance: float = 1e-10) -> np.ndarray:
    """The same weights by solving the QP with cvxpy and the Clarabel solver.

    ``min ||w||^2`` s.t. ``sum w = 0``, ``sum w j = 0``, ``sum w j^2 = 2``. Solved in the
    variable ``y = Q^3 w`` (of order one) with the ages scaled to ``s = j/Q``, i.e.
    ``sum y = 0``, ``sum y s = 0``, ``sum y s^2 = 2 Q``, objective ``||y||^2 / Q`` (a fixed
    scaling that does not move the minimiser), so the solver's tolerances stay meaningful for
    large ``Q``.

    Parameters
    ----------
    Q : int
        Queue size, ``Q >= 2`` [-].
    tolerance : float
        Clarabel gap and feasibility tolerances [-].

    Returns
    -------
    numpy.ndarray
        Weights, shape ``(Q+1,)``, newest sample first [-].

    Raises
    ------
    RuntimeError
        If the solver does not report an optimal solution (the problem is always feasible).
    """
    import cvxpy as cp

    Q = check_queue(Q)
    s = np.arange(Q + 1, dtype=float) / Q
    y = cp.Variable(Q + 1)
    problem = cp.Problem(
        cp.Minimize(cp.sum_squares(y) / Q),
        [cp.sum(y) == 0, s @ y == 0, (s * s) @ y == 2.0 * Q],
    )
    problem.solve(
        solver=cp.CLARABEL,
        tol_gap_abs=tolerance,
        tol_gap_rel=tolerance,
        tol_feas=tolerance,
        tol_ktratio=tolerance,
    )
    if problem.status != cp.OPTIMAL:
        raise RuntimeError(
            f"acceleration weights QP for Q={Q} ended with status {problem.status!r}"
        )
    return np.asarray(y.value, dtype=float) / float(Q) ** 3


def acceleration_variance_factor(Q: int) -> float:
    """``w^T w = 720 / ((Q-1) Q (Q+1) (Q+2) (Q+3))`` [-].

    ``Var[ah] = sx^2 * w^T w / dt^4`` for i.i.d. position error of standard deviation ``sx``.
    """
    Q = check_queue(Q)
    return 720.0 / ((Q - 1.0) * Q * (Q + 1.0) * (Q + 2.0) * (Q + 3.0))


def acceleration_std(sigma_x, dt, Q: int) -> float:
    """Standard deviation of the acceleration estimate for i.i.d. position error.

    ``sd[ah] = sx * sqrt(w^T w) / dt^2``.

    Parameters
    ----------
    sigma_x : float
        Standard deviation of the position error [m].
    dt : float
        Sampling interval [s].
    Q : int
        Queue size, ``Q >= 2`` [-].

    Returns
    -------
    float
        Standard deviation [m/s^2].
    """
    try:
        sx = float(sigma_x)
    except (TypeError, ValueError):
        raise ValueError(f"sigma_x must be a finite non-negative number, got {sigma_x!r}") from None
    if not math.isfinite(sx) or sx < 0:
        raise ValueError(f"sigma_x must be a finite non-negative number, got {sigma_x!r}")
    dt = check_dt(dt)
    return sx * math.sqrt(acceleration_variance_factor(Q)) / (dt * dt)


def acceleration_series(positions, dt, Q: int) -> np.ndarray:
    """Acceleration series by the minimum-variance weights rolled over a position series.

    For sample ``i >= Q``: ``a_i = sum_j w_j x_{i-j} / dt^2`` (``w`` from
    :func:`acceleration_weights`), computed for all samples at once as a convolution per axis.
    ``a_i`` refers to time ``t_i - Q dt / 2`` (the queue centre; a lag of ``Q/2`` samples).

    The first samples have no full queue and are handled explicitly: sample ``i`` for
    ``2 <= i < Q`` uses the queue of all samples ``0..i`` (weights of size ``i``, referring
    to ``t_i - i dt / 2``, with the larger variance ``sx^2 * 720/((i-1)i(i+1)(i+2)(i+3)) / dt^4``);
    samples 0 and 1 take the value of sample 2 (the second difference of samples 0, 1, 2,
    which refers to sample 1). The output holds no NaN for finite input.

    Parameters
    ----------
    positions : array_like
        Positions, shape ``(n,)`` or ``(n, d)``, uniformly sampled, oldest first [m].
    dt : float
        Sampling interval [s].
    Q : int
        Queue size, ``Q >= 2``; needs ``n >= Q + 1`` [-].

    Returns
    -------
    numpy.ndarray
        Acceleration per sample and axis, same shape as ``positions`` [m/s^2].

    Raises
    ------
    ValueError
        For a bad ``Q`` or ``dt``, non-finite positions, a wrong shape or fewer than ``Q + 1``
        samples.
    """
    Q = check_queue(Q)
    dt = check_dt(dt)
    x = check_positions(positions, Q)
    n = x.shape[0]
    X = x[:, None] if x.ndim == 1 else x
    X = X - X[0]  # the weights sum to zero: a shift changes nothing but rounding
    d = X.shape[1]
    out = np.empty((n, d))
    taps = acceleration_weights(Q) / (dt * dt)
    for k in range(d):
        out[Q:, k] = np.convolve(np.ascontiguousarray(X[:, k]), taps, mode="valid")
    for i in range(2, Q):  # the head: at most Q-2 short queues, not a loop over the series
        out[i] = acceleration_weights(i) @ X[i::-1] / (dt * dt)
    out[:2] = out[2]
    return out[:, 0] if x.ndim == 1 else out


def acceleration_series_times(time_s, positions, Q: int, *, chunk_size: int = 65536) -> np.ndarray:
    """Acceleration as the second derivative of the least-squares parabola at the real times.

    For sample ``i >= Q`` a parabola ``x = b0 + b1 tau + b2 tau^2`` is fitted to
    ``(t_j, x_j)``, ``j = i-Q..i``, with ``tau = t_j - mean(t)`` over the window, and
    ``a_i = 2 b2``. With ``p_j = tau_j^2 - (sum tau^3 / sum tau^2) tau_j - mean(tau^2)`` (the
    part of ``tau^2`` orthogonal to 1 and ``tau``), ``b2 = sum p x / sum p^2``. On uniform
    times this equals :func:`acceleration_series` (the minimum-variance weights are this
    parabola's second derivative). Exact for quadratic motion at any times; the estimate
    refers to about the window's mean time (exactly for uniform times, see the module
    docstring). Samples ``2 <= i < Q`` use samples ``0..i``; samples 0 and 1 take the value
    of sample 2. Vectorised over windows (in chunks of ``chunk_size`` rows); times are
    centred per window, so absolute epoch times lose no precision.

    Parameters
    ----------
    time_s : array_like
        Sample times, shape ``(n,)``, strictly increasing [s].
    positions : array_like
        Positions, shape ``(n,)`` or ``(n, d)`` [m].
    Q : int
        Queue size, ``Q >= 2``; needs ``n >= Q + 1`` [-].
    chunk_size : int
        Rows per vectorised block [-].

    Returns
    -------
    numpy.ndarray
        Acceleration, same shape as ``positions`` [m/s^2].
    """
    Q = check_queue(Q)
    x = check_positions(positions, Q)
    n = x.shape[0]
    try:
        t = np.asarray(time_s, dtype=float)
    except (TypeError, ValueError):
        raise ValueError("time_s must be a numeric one-dimensional array") from None
    if t.shape != (n,):
        raise ValueError(f"time_s must have shape ({n},) like positions, got {t.shape}")
    if not np.all(np.isfinite(t)):
        bad = int(np.flatnonzero(~np.isfinite(t))[0])
        raise ValueError(f"time_s contains NaN or infinite values (first at sample {bad})")
    if np.any(np.diff(t) <= 0):
        bad = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
        raise ValueError(f"time_s must be strictly increasing (sample {bad})")
    X = x[:, None] if x.ndim == 1 else x
    X = X - X[0]
    out = np.empty(X.shape)

    def second_derivative(tw: np.ndarray, xw: np.ndarray) -> np.ndarray:
        # tw: (m, L) window times; xw: (m, d, L) window positions
        tau = tw - tw.mean(axis=1, keepdims=True)
        t2 = tau * tau
        c = (t2 * tau).sum(axis=1, keepdims=True) / t2.sum(axis=1, keepdims=True)
        p = t2 - c * tau - t2.mean(axis=1, keepdims=True)
        den = np.einsum("ij,ij->i", p, p)
        return 2.0 * np.einsum("idj,ij->id", xw, p) / den[:, None]

    from numpy.lib.stride_tricks import sliding_window_view

    tw = sliding_window_view(t, Q + 1)
    xw = sliding_window_view(X, Q + 1, axis=0)
    step = max(1, int(chunk_size))
    for start in range(0, n - Q, step):
        stop = min(n - Q, start + step)
        out[Q + start : Q + stop] = second_derivative(tw[start:stop], xw[start:stop])
    for i in range(2, Q):  # the head: at most Q-2 shorter windows
        out[i] = second_derivative(t[None, : i + 1], X[: i + 1].T[None])[0]
    out[:2] = out[2]
    return out[:, 0] if x.ndim == 1 else out
