"""Velocity from a queue of position samples: the optimal weighted backward difference.

Thesis Eq. 3.6-3.38 and Algorithm 1.

The queue ``X = [x_k, x_{k-1}, ..., x_{k-Q}]`` holds the newest ``Q+1`` positions, newest first,
sampled every ``dt``. The estimate is ``vh = Phi^T X / dt`` with ``Phi = D_Q^T alpha``, where
row ``j`` (1-based) of ``D_Q`` is the backward difference quotient over ``j`` steps,
``(e_1 - e_{j+1}) / j``, and ``sum(alpha) = 1``. Minimising the variance ``alpha^T A alpha``,
``A = D_Q D_Q^T``, gives (Eq. 3.37, 3.38)::

    Phi_k = (Q/2 - (k-1)) * 12 / (Q(Q+1)(Q+2)),   k = 1..Q+1,
    Phi^T Phi = 12 / (Q(Q+1)(Q+2)),

the slope of a least-squares straight line through the queue. The same vector is available
from the KKT system (:func:`weights_kkt`), the convex QP (:func:`weights_qp`) and an explicit
least-squares fit (:func:`least_squares_slope_weights`), which the tests compare.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "difference_matrix",
    "optimal_weights",
    "weights_kkt",
    "weights_qp",
    "least_squares_slope_weights",
    "weights_variance_factor",
    "velocity_std",
    "queue_size",
    "queue_size_loop",
    "velocity_series",
    "velocity_series_times",
    "two_point_velocity",
]


# ----------------------------------------------------------------------------- validation
# Argument checks shared by the estimators (velocity, acceleration, noise, consumption).


def check_queue(Q, name: str = "Q") -> int:
    """A queue size checked: an integer >= 1 (``name`` in the message) [-]."""
    if isinstance(Q, bool) or not isinstance(Q, (int, np.integer)):
        raise ValueError(f"{name} must be a positive integer, got {Q!r}")
    if Q < 1:
        raise ValueError(f"{name} must be a positive integer, got {Q!r}")
    return int(Q)


def check_dt(dt) -> float:
    """A sample step checked: a finite positive number [s]."""
    try:
        x = float(dt)
    except (TypeError, ValueError):
        raise ValueError(f"dt must be a finite positive number, got {dt!r}") from None
    if not math.isfinite(x) or x <= 0:
        raise ValueError(f"dt must be a finite positive number, got {dt!r}")
    return x


def check_positions(positions, Q: int, name: str = "positions") -> np.ndarray:
    """Positions checked as a finite ``(n,)`` or ``(n, d)`` array of at least ``Q + 1`` samples
    [m]."""
    try:
        x = np.asarray(positions, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a numeric array of shape (n,) or (n, d)") from None
    if x.ndim not in (1, 2):
        raise ValueError(f"{name} must have shape (n,) or (n, d), got shape {x.shape}")
    if x.ndim == 2 and x.shape[1] < 1:
        raise ValueError(f"{name} must have at least one coordinate column, got shape {x.shape}")
    n = x.shape[0]
    if n < Q + 1:
        raise ValueError(f"{name} has {n} samples; the queue size Q={Q} needs at least {Q + 1}")
    if not np.all(np.isfinite(x)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(x.reshape(n, -1)), axis=1))[0])
        raise ValueError(f"{name} contains NaN or infinite values (first at sample {bad})")
    return x


def check_times(time_s, n: int, name: str = "time_s") -> np.ndarray:
    """Sample times checked: ``n`` finite, strictly increasing values [s]."""
    try:
        t = np.asarray(time_s, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a numeric one-dimensional array") from None
    if t.ndim != 1:
        raise ValueError(f"{name} must be one-dimensional, got shape {t.shape}")
    if t.shape[0] != n:
        raise ValueError(f"{name} has {t.shape[0]} samples but positions has {n}")
    if not np.all(np.isfinite(t)):
        bad = int(np.flatnonzero(~np.isfinite(t))[0])
        raise ValueError(f"{name} contains NaN or infinite values (first at sample {bad})")
    d = np.diff(t)
    if np.any(d <= 0):
        bad = int(np.flatnonzero(d <= 0)[0]) + 1
        kind = "repeated" if d[bad - 1] == 0 else "unsorted"
        raise ValueError(
            f"{name} must be strictly increasing; {kind} timestamp at sample {bad} "
            f"({t[bad - 1]!r} then {t[bad]!r})"
        )
    return t


# ----------------------------------------------------------------------------- the weights


def difference_matrix(Q: int) -> np.ndarray:
    """The ``Q x (Q+1)`` matrix ``D_Q`` of backward difference quotients (Eq. 3.8-3.10).

    Row ``j`` (1-based) is ``(e_1 - e_{j+1}) / j``: applied to a queue ``X`` (newest first) it
    gives ``(x_k - x_{k-j}) / j``, the displacement per step over ``j`` steps.

    Parameters
    ----------
    Q : int
        Queue size [-].

    Returns
    -------
    numpy.ndarray
        ``D_Q``, shape ``(Q, Q+1)`` [-].
    """
    Q = check_queue(Q)
    j = np.arange(1, Q + 1, dtype=float)
    D = np.zeros((Q, Q + 1))
    D[:, 0] = 1.0 / j
    D[np.arange(Q), np.arange(1, Q + 1)] = -1.0 / j
    return D


def optimal_weights(Q: int) -> np.ndarray:
    """Optimal weights Phi of the backward-difference velocity estimate (Eq. 3.37).

    ``Phi_k = (Q/2 - (k-1)) * 12 / (Q(Q+1)(Q+2))`` for ``k = 1..Q+1``.

    Parameters
    ----------
    Q : int
        Queue size: the estimate uses ``Q + 1`` samples [-].

    Returns
    -------
    numpy.ndarray
        Weights, shape ``(Q+1,)``, newest sample first; ``vh = Phi @ X / dt`` [-].
    """
    Q = check_queue(Q)
    k = np.arange(Q + 1, dtype=float)
    return (Q / 2.0 - k) * 12.0 / (Q * (Q + 1.0) * (Q + 2.0))


def weights_kkt(Q: int) -> np.ndarray:
    """Phi from the KKT system of the variance-minimising QP (Eq. 3.20-3.23).

    Builds ``D_Q`` and ``A = D_Q D_Q^T`` explicitly and solves the stationarity and feasibility
    conditions of ``min alpha^T A alpha`` s.t. ``1^T alpha = 1``::

        [ 2A   1 ] [alpha ]   [0]
        [ 1^T  0 ] [lambda] = [1]

    then returns ``Phi = D_Q^T alpha``.

    Parameters
    ----------
    Q : int
        Queue size [-].

    Returns
    -------
    numpy.ndarray
        Phi, shape ``(Q+1,)``, newest sample first [-].
    """
    Q = check_queue(Q)
    D = difference_matrix(Q)
    A = D @ D.T
    K = np.zeros((Q + 1, Q + 1))
    K[:Q, :Q] = 2.0 * A
    K[:Q, Q] = 1.0
    K[Q, :Q] = 1.0
    rhs = np.zeros(Q + 1)
    rhs[Q] = 1.0
    sol = np.linalg.solve(K, rhs)
    return D.T @ sol[:Q]


def weights_qp(Q: int, *, tolerance: float = 1e-12) -> np.ndarray:
    """Phi by solving the convex QP of Eq. 3.17 with cvxpy and the Clarabel solver.

    ``min_alpha ||D_Q^T alpha||^2`` (``= alpha^T A alpha``) subject to ``1^T alpha = 1``;
    returns ``Phi = D_Q^T alpha``. The optimum is of order ``1/Q^3``, so the objective is
    multiplied by ``Q^3`` (a fixed scale that does not move the minimiser) to keep the solver's
    absolute tolerances meaningful at large ``Q``; solver tolerances are set to ``tolerance``.

    Parameters
    ----------
    Q : int
        Queue size [-].
    tolerance : float
        Clarabel gap and feasibility tolerances [-].

    Returns
    -------
    numpy.ndarray
        Phi, shape ``(Q+1,)``, newest sample first [-].

    Raises
    ------
    RuntimeError
        If the solver does not report an optimal solution.
    """
    Q = check_queue(Q)
    import cvxpy as cp

    D = difference_matrix(Q)
    alpha = cp.Variable(Q)
    scale = float(Q) ** 1.5
    objective = cp.Minimize(cp.sum_squares(scale * (D.T @ alpha)))
    problem = cp.Problem(objective, [cp.sum(alpha) == 1])
    problem.solve(
        solver=cp.CLARABEL,
        tol_gap_abs=tolerance,
        tol_gap_rel=tolerance,
        tol_feas=tolerance,
        tol_ktratio=tolerance,
    )
    if problem.status != cp.OPTIMAL:
        raise RuntimeError(f"weights QP for Q={Q} ended with status {problem.status!r}")
    return D.T @ np.asarray(alpha.value, dtype=float)


def least_squares_slope_weights(Q: int) -> np.ndarray:
    """Weights of the least-squares slope of a straight line through ``Q+1`` samples.

    Sample ``k`` (0 = newest) sits at time ``-k`` (in steps); the slope of the fitted line
    ``x = a + b*t`` is ``b = w^T X`` with ``w`` the second row of the pseudo-inverse of the
    design matrix ``[1, t]``. Computed numerically, independent of Eq. 3.37.

    Parameters
    ----------
    Q : int
        Queue size [-].

    Returns
    -------
    numpy.ndarray
        ``w``, shape ``(Q+1,)``, newest sample first [1/step].
    """
    Q = check_queue(Q)
    t = -np.arange(Q + 1, dtype=float)
    V = np.column_stack([np.ones(Q + 1), t])
    return np.linalg.pinv(V)[1]


def weights_variance_factor(Q: int) -> float:
    """``Phi^T Phi = 12 / (Q(Q+1)(Q+2))`` (Eq. 3.38) [-].

    The velocity variance for i.i.d. position error of std ``sx`` is
    ``sx^2 * Phi^T Phi / dt^2``.
    """
    Q = check_queue(Q)
    return 12.0 / (Q * (Q + 1.0) * (Q + 2.0))


def velocity_std(sigma_x, dt, Q: int) -> float:
    """Standard deviation of the velocity estimate for i.i.d. position error.

    ``sigma_v = sigma_x * sqrt(Phi^T Phi) / dt`` (Eq. 3.13, 3.38).

    Parameters
    ----------
    sigma_x : float
        Standard deviation of the position error [m].
    dt : float
        Sampling interval [s].
    Q : int
        Queue size [-].

    Returns
    -------
    float
        ``sigma_v`` [m/s].
    """
    sx = check_sigma(sigma_x)
    dt = check_dt(dt)
    return sx * math.sqrt(weights_variance_factor(Q)) / dt


def check_sigma(sigma_x, name: str = "sigma_x") -> float:
    """A noise std checked: a finite non-negative number [m]."""
    try:
        sx = float(sigma_x)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite non-negative number, got {sigma_x!r}") from None
    if not math.isfinite(sx) or sx < 0:
        raise ValueError(f"{name} must be a finite non-negative number, got {sigma_x!r}")
    return sx


def _queue_args(sigma_x, dt, target_velocity_variance):
    sx = check_sigma(sigma_x)
    dt = check_dt(dt)
    try:
        target = float(target_velocity_variance)
    except (TypeError, ValueError):
        target = float("nan")
    if not math.isfinite(target) or target <= 0:
        raise ValueError(
            "target_velocity_variance must be a finite positive number, "
            f"got {target_velocity_variance!r}"
        )
    return sx, dt, target


_TIE_RTOL = 1e-12


def _meets_target(sx: float, dt: float, target: float, phi_t_phi: float) -> bool:
    """``sx^2 * Phi^T Phi / dt^2 <= target``, ties within a relative ``1e-12`` counted as met.

    The tolerance makes the decision independent of how ``Phi^T Phi`` was rounded (closed form
    or dot product) when the variance equals the target.
    """
    return sx * sx * phi_t_phi / (dt * dt) <= target * (1.0 + _TIE_RTOL)


def queue_size(sigma_x, dt, target_velocity_variance=1.0) -> int:
    """Smallest queue size whose velocity variance meets a target (Algorithm 1, closed form).

    Algorithm 1 increases Q from 1 while ``Phi^T Phi > dt^2 * target / sigma_x^2``. With
    ``Phi^T Phi = 12/(Q(Q+1)(Q+2))`` (Eq. 3.38) the answer is the smallest ``Q >= 1`` with
    ``Q(Q+1)(Q+2) >= 12 * sigma_x^2 / (dt^2 * target)``, found from the real cube root and
    corrected by at most a few integer steps. :func:`queue_size_loop` is the literal loop.
    A variance within a relative 1e-12 of the target counts as meeting it (in both).

    Parameters
    ----------
    sigma_x : float
        Standard deviation of the position error [m].
    dt : float
        Sampling interval [s].
    target_velocity_variance : float
        Largest admissible variance of the velocity estimate [(m/s)^2].

    Returns
    -------
    int
        Queue size Q [-].
    """
    sx, dt, target = _queue_args(sigma_x, dt, target_velocity_variance)
    if sx == 0:
        return 1
    bound = dt * dt * target / (sx * sx)
    if bound <= 0:  # underflow: sigma_x enormous against dt
        raise ValueError(
            f"sigma_x={sigma_x!r} is too large for dt={dt!r}: no finite queue meets the target"
        )
    need = 12.0 / bound
    if not math.isfinite(need) or need > 1e45:
        raise ValueError(
            f"sigma_x={sigma_x!r} with dt={dt!r} needs an unreasonably long queue (> 1e15)"
        )
    Q = max(1, int(math.floor(math.cbrt(need))) - 1)
    while not _meets_target(sx, dt, target, weights_variance_factor(Q)):
        Q += 1
    while Q > 1 and _meets_target(sx, dt, target, weights_variance_factor(Q - 1)):
        Q -= 1
    return Q


def queue_size_loop(sigma_x, dt, target_velocity_variance=1.0, *, max_queue=10**6) -> int:
    """Algorithm 1 of the thesis, literally: grow Q while the velocity variance is too large.

    ``Q = 1; while Phi^T Phi > dt^2 * target / sigma_x^2: Q += 1``, with ``Phi`` from
    :func:`optimal_weights` and ``Phi^T Phi`` computed as the dot product. O(Q^2); use
    :func:`queue_size` in production.

    Parameters
    ----------
    sigma_x : float
        Standard deviation of the position error [m].
    dt : float
        Sampling interval [s].
    target_velocity_variance : float
        Largest admissible variance of the velocity estimate [(m/s)^2].
    max_queue : int
        Give up (``ValueError``) beyond this queue size [-].

    Returns
    -------
    int
        Queue size Q [-].
    """
    sx, dt, target = _queue_args(sigma_x, dt, target_velocity_variance)
    Q = 1
    while True:
        phi = optimal_weights(Q)
        if _meets_target(sx, dt, target, float(phi @ phi)):
            return Q
        Q += 1
        if Q > max_queue:
            raise ValueError(f"no queue size up to max_queue={max_queue} meets the target")


# ----------------------------------------------------------------------------- series


def _head_slopes(x: np.ndarray, t: np.ndarray | None, Q: int) -> np.ndarray:
    """Least-squares slopes for samples 1..Q-1 over all samples 0..i (shorter queues).

    ``x`` has shape (n, d); returns shape (Q-1, d) for rows 1..Q-1 (empty when Q == 1), in
    position units per time unit (per step when ``t`` is None). O(Q) running sums of the
    positions and times taken relative to the first sample, which keeps them small::

        slope_i = (S_tx - S_t S_x / m) / (S_tt - S_t^2 / m),   m = i + 1
    """
    d = x.shape[1]
    if Q <= 1:
        return np.empty((0, d))
    xs = x[:Q] - x[0]
    ts = np.arange(Q, dtype=float) if t is None else t[:Q] - t[0]
    m = np.arange(1, Q + 1, dtype=float)[:, None]
    s_t = np.cumsum(ts)[:, None]
    s_tt = np.cumsum(ts * ts)[:, None]
    s_x = np.cumsum(xs, axis=0)
    s_tx = np.cumsum(ts[:, None] * xs, axis=0)
    num = s_tx - s_t * s_x / m
    den = s_tt - s_t * s_t / m
    return num[1:] / den[1:]


def velocity_series(positions, dt, Q: int) -> np.ndarray:
    """Velocity series by the optimal weights rolled over a uniformly sampled position series.

    For sample ``i >= Q``: ``v_i = sum_k Phi_k x_{i-k} / dt`` (Eq. 3.24, 3.37), computed for
    all samples at once as a convolution per axis (no Python loop over samples).

    The first ``Q`` samples have no full queue and are handled explicitly: sample ``i`` for
    ``1 <= i < Q`` uses the shorter queue of all its ``Q' = i`` predecessors, i.e. the optimal
    weights of size ``i`` (the least-squares slope through samples ``0..i``); sample 0 takes
    the value of sample 1 (the forward difference ``(x_1 - x_0)/dt``). The output never holds
    NaN for finite input. The early samples have a larger variance,
    ``sigma_x^2 * 12/(i(i+1)(i+2)) / dt^2``.

    Parameters
    ----------
    positions : array_like
        Positions, shape ``(n,)`` or ``(n, d)``, uniformly sampled, oldest first [m].
    dt : float
        Sampling interval [s].
    Q : int
        Queue size; needs ``n >= Q + 1`` [-].

    Returns
    -------
    numpy.ndarray
        Velocity per sample and axis, same shape as ``positions`` [m/s].

    Raises
    ------
    ValueError
        For a bad ``Q`` or ``dt``, non-finite positions or fewer than ``Q + 1`` samples.
    """
    Q = check_queue(Q)
    dt = check_dt(dt)
    x = check_positions(positions, Q)
    one_d = x.ndim == 1
    X = x[:, None] if one_d else x
    n, d = X.shape
    taps = optimal_weights(Q) / dt
    if one_d:
        # (d = 1) one full convolution: its first n outputs are v_i for i >= Q (the first Q
        # are partial sums, overwritten below); no copy of the bulk
        out = np.convolve(x, taps, mode="full")[:n]
        out[1:Q] = _head_slopes(X, None, Q)[:, 0] / dt
        out[0] = out[1]  # forward difference (x_1 - x_0)/dt
        return out
    out = np.empty((n, d))
    for j in range(d):
        col = np.ascontiguousarray(X[:, j])
        out[Q:, j] = np.convolve(col, taps, mode="valid")
    out[1:Q] = _head_slopes(X, None, Q) / dt
    out[0] = out[1]  # forward difference (x_1 - x_0)/dt
    return out


def two_point_velocity(positions, dt) -> np.ndarray:
    """Two-point backward difference ``(x_i - x_{i-1}) / dt``, the thesis baseline (Q = 1).

    Sample 0 takes the value of sample 1.

    Parameters
    ----------
    positions : array_like
        Positions, shape ``(n,)`` or ``(n, d)``, uniformly sampled, ``n >= 2`` [m].
    dt : float
        Sampling interval [s].

    Returns
    -------
    numpy.ndarray
        Velocity, same shape as ``positions`` [m/s].
    """
    return velocity_series(positions, dt, 1)


def velocity_series_times(
    time_s, positions, Q: int, *, chunk_size: int | None = None
) -> np.ndarray:
    """Velocity as the least-squares slope over the last ``Q+1`` samples at their real times.

    For sample ``i >= Q`` the slope of the straight line fitted to ``(t_j, x_j)``,
    ``j = i-Q..i``: ``sum_j (t_j - tbar)(x_j - xbar) / sum_j (t_j - tbar)^2``. On uniform times
    this equals :func:`velocity_series` (Phi of Eq. 3.37 is that slope,
    :func:`least_squares_slope_weights`). Early samples
    are handled as there: sample ``i < Q`` uses samples ``0..i``, sample 0 the value of
    sample 1. Vectorised over windows, processed in blocks of ``chunk_size`` windows to bound
    memory (by default about 4 million window elements, some 32 MB, per block); times are
    centred per window, so absolute epoch times lose no precision.

    Parameters
    ----------
    time_s : array_like
        Sample times, shape ``(n,)``, strictly increasing [s].
    positions : array_like
        Positions, shape ``(n,)`` or ``(n, d)`` [m].
    Q : int
        Queue size [-].
    chunk_size : int, optional
        Windows per vectorised block [-].

    Returns
    -------
    numpy.ndarray
        Velocity, same shape as ``positions`` [m/s].
    """
    Q = check_queue(Q)
    x = check_positions(positions, Q)
    n = x.shape[0]
    t = check_times(time_s, n)
    one_d = x.ndim == 1
    X = x[:, None] if one_d else x
    d = X.shape[1]
    out = np.empty((n, d))
    from numpy.lib.stride_tricks import sliding_window_view

    tw = sliding_window_view(t, Q + 1)  # (n-Q, Q+1), oldest first within a window
    xw = sliding_window_view(X, Q + 1, axis=0)  # (n-Q, d, Q+1)
    if chunk_size is None:
        step = max(1, (1 << 22) // ((Q + 1) * d))
    else:
        step = max(1, int(chunk_size))
    for start in range(0, n - Q, step):
        stop = min(n - Q, start + step)
        tt = tw[start:stop] - tw[start:stop, -1:]  # relative to the newest sample
        tc = tt - tt.mean(axis=1, keepdims=True)
        den = np.einsum("ij,ij->i", tc, tc)
        xx = xw[start:stop] - xw[start:stop, :, -1:]
        out[Q + start : Q + stop] = np.einsum("idj,ij->id", xx, tc) / den[:, None]
    out[1:Q] = _head_slopes(X, t, Q)
    out[0] = out[1]  # forward difference (x_1 - x_0)/(t_1 - t_0)
    return out[:, 0] if one_d else out
