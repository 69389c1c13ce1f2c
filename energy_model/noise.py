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
as Algorithm 1 does with the i.i.d. formula (``criterion="variance"``).

A variance target ignores the motion: on a vehicle whose speed changes, a longer queue lowers
the noise but adds lag and curvature error. ``criterion="mse"`` minimises instead the
predicted mean squared velocity error along the track (:func:`predicted_velocity_mse`)::

    MSE(Q) = Var_noise(Q) + E[b_Q^2],
    b_Q = j dt^2 (3Q^2 + 6Q - 4) / 120                       (at the queue centre),
    b_Q = -a Q dt / 2 + j dt^2 ((3Q^2 + 6Q - 4)/120 - Q^2/8)  (at the newest sample),

the model error of the least-squares slope on a motion with acceleration ``a`` and jerk
``j`` (exact for a cubic). ``E[a^2]`` and ``E[j^2]`` along the track are measured on the trace
itself by cubic least-squares fits over ``Q + 2`` samples, minus the fits' own noise variance
(:func:`motion_power`); the noise is then estimated from cubic rather than straight-line fits
(``degree=3``) so that the motion within a window is not counted as noise.

Limits (measured on the GSDC phone drives, 1 Hz): the phone error is correlated over about a
second (differences negatively correlated at lags 1-2), which the white + random-walk model
reads as a random walk; it then over-predicts the noise of long queues several-fold, which
pushes the MSE choice towards longer queues than the best (see :mod:`energy_model.studies.gsdc` for
the figures, and for the model-error term, which decides there).

Where an independent speed measurement exists (receiver Doppler speed over ground, an
on-board speed), :func:`reference_queue_size` picks the queue by the least RMS difference to
it at the queue centre: with the reference error independent of the position error this is
the MSE-optimal queue, without any noise model.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from . import budget
from .velocity import check_dt, optimal_weights, velocity_series, weights_variance_factor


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


@lru_cache(maxsize=64)
def _residual_projector(w: int, degree: int) -> np.ndarray:
    """``M_w = I - H_w``: residual projector of a least-squares polynomial of ``degree`` over
    ``w`` equally spaced samples [-] (computed once per ``(w, degree)``; read-only)."""
    u = (np.arange(w, dtype=float) - (w - 1) / 2.0) / w
    X = np.vander(u, degree + 1, increasing=True)
    M = np.eye(w) - X @ np.linalg.pinv(X)
    M.flags.writeable = False
    return M


def _window_rss_rows(x: np.ndarray, w: int, degree: int = 1) -> np.ndarray:
    """Residual sum of squares of the least-squares polynomial fit of ``degree`` (a straight
    line by default) over every window of ``w`` samples, shape ``(n - w + 1, d)``: row ``i``
    is the window starting at sample ``i`` [m^2]. The windows of a contiguous slice
    ``x[a:b]`` are rows ``a .. b - w`` of the same array."""
    win = np.lib.stride_tricks.sliding_window_view(x, w, axis=0)  # (n-w+1, d, w)
    if degree == 1:
        t = np.arange(w, dtype=float) - (w - 1) / 2.0
        c = win - win.mean(axis=-1, keepdims=True)
        sxx = float(t @ t)
        return np.einsum("...i,...i->...", c, c) - (c @ t) ** 2 / sxx
    # x^T M x as |M x|^2 (M symmetric, idempotent): on positions of kilometres the sum of
    # r_i x_i cancels to the RSS from terms 10^4 times larger (relative error ~1e-8).
    r = win @ _residual_projector(w, degree)
    return np.einsum("...i,...i->...", r, r)


def _window_rss(x: np.ndarray, w: int, degree: int = 1) -> float:
    """Mean residual sum of squares of least-squares polynomial fits of ``degree`` (a straight
    line by default) over all windows of ``w`` samples, averaged over windows and columns
    [m^2]."""
    return float(_window_rss_rows(x, w, degree).mean())


@lru_cache(maxsize=64)
def _rw_residual_trace(w: int, degree: int = 1) -> float:
    """``tr(M_w C_w)``: expected RSS of a polynomial fit (a line by default) to a unit random
    walk over ``w`` samples."""
    i = np.arange(1, w + 1, dtype=float)
    C = np.minimum.outer(i, i)
    if degree == 1:
        X = np.column_stack([np.ones(w), i])
        H = X @ np.linalg.solve(X.T @ X, X.T)
        return float(np.trace((np.eye(w) - H) @ C))
    return float(np.trace(_residual_projector(w, degree) @ C))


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
        Longest local-fit window used [samples].
    random_walk_se_m2ps : float
        Standard error of ``random_walk_m2ps`` from its spread over contiguous blocks of the
        trace (NaN for short traces) [m^2/s]; a rate below three standard errors is reported as
        0 (not resolved).
    fit_degree : int
        Degree of the local polynomial fits the estimate came from [-].
    """

    sigma_white_m: float
    random_walk_m2ps: float
    sigma_detrended_m: float
    dt_s: float
    n_samples: int
    max_window: int
    random_walk_se_m2ps: float = float("nan")
    fit_degree: int = 1

    def filter_variance(self, weights) -> float:
        """Variance of ``weights @ x`` (samples in time order) under this noise [m^2].

        ``sigma_w^2 w^T w + q dt sum_m S_m^2`` with the tail sums ``S_m = sum_{k >= m} w_k``,
        ``m = 1..len-1``; exact for the random-walk part when ``sum w = 0`` (any difference
        filter: velocity, acceleration, jerk weights), which is required.

        Parameters
        ----------
        weights : array_like
            Filter weights, shape ``(m,)`` [-]; divide the result by ``dt^(2 r)`` for an
            ``r``-th derivative.
        """
        w = np.asarray(weights, dtype=float)
        if w.ndim != 1 or w.size < 2 or not np.all(np.isfinite(w)):
            raise ValueError("weights must be a finite 1-D array of at least 2 values")
        if abs(w.sum()) > 1e-9 * max(1.0, float(np.abs(w).sum())):
            raise ValueError("weights must sum to zero (a difference filter)")
        tails = np.cumsum(w[::-1])[::-1][1:]
        dt = self.dt_s
        return float(self.sigma_white_m**2 * (w @ w) + self.random_walk_m2ps * dt * (tails @ tails))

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


def _fit_parts(rss: np.ndarray, design: np.ndarray):
    """Non-negative least squares of the mean window RSS (one per window length, [m^2]) on
    the white and random-walk terms; returns ``(sigma_w^2, q dt)`` (``q dt = 0`` when
    ``design`` has one column)."""
    from scipy.optimize import nnls

    # relative weighting: each window's equation scaled by its white-noise term
    scale = 1.0 / design[:, 0]
    coef, _ = nnls(design * scale[:, None], rss * scale)
    return float(coef[0]), float(coef[1]) if coef.size > 1 else 0.0


def estimate_position_noise(
    positions, dt, *, max_window: int = 12, degree: int = 1
) -> PositionNoise:
    """Estimate the positioning noise that matters for differencing, from the trace alone.

    Parameters
    ----------
    positions : array_like
        Positions, shape ``(n,)`` or ``(n, d)`` (each column one axis; the noise is pooled
        over axes) [m].
    dt : float
        Sampling interval [s].
    max_window : int
        Longest local-fit window [samples], at least ``degree + 3``.
    degree : int
        Degree of the local least-squares polynomials whose residuals measure the noise
        (1: straight lines, as in the module docstring; 2 or 3 absorb the vehicle's
        acceleration and jerk over the window, for coarse sampling of a vehicle whose speed
        changes within a window). The residual-variance factor becomes ``w - degree - 1``
        and ``M_w`` the residual projector of that polynomial.

    Returns
    -------
    PositionNoise
        White std, random-walk rate, detrended total std.
    """
    x = _positions_matrix(positions)
    dt = check_dt(dt)
    if (
        isinstance(degree, bool)
        or not isinstance(degree, (int, np.integer))
        or not 1 <= degree <= 4
    ):
        raise ValueError(f"degree must be an integer in 1..4, got {degree!r}")
    degree = int(degree)
    lowest = max(4, degree + 3)
    if isinstance(max_window, bool) or not isinstance(max_window, (int, np.integer)):
        raise ValueError(f"max_window must be an integer >= {lowest}, got {max_window!r}")
    if max_window < lowest:
        raise ValueError(
            f"max_window must be an integer >= {lowest} (degree {degree}), got {max_window!r}"
        )
    n = x.shape[0]
    wmax = int(min(max_window, n // 3))
    if wmax < lowest:
        raise ValueError(
            f"positions needs at least {3 * lowest} samples to estimate the noise, got {n}"
        )
    ws = np.arange(degree + 2, wmax + 1)
    design = np.column_stack([ws - degree - 1.0, [_rw_residual_trace(int(w), degree) for w in ws]])
    # Every window's RSS once, on the whole trace: a block's windows are a slice of its rows.
    widths = ws.tolist()
    rows = [_window_rss_rows(x, w, degree) for w in widths]
    rss = np.array([float(r.mean()) for r in rows])
    var_white, step_var = _fit_parts(rss, design)
    # Significance of the slow part: spread of the estimate over contiguous blocks. Under a
    # strong white part a small random-walk rate is not resolved, and a spurious one would
    # dominate the predicted variance of long queues; below 3 standard errors it is set to 0
    # (on i.i.d. noise of 4 m std, 474 samples: a spurious rate in 0.5 % of traces; on
    # Gauss-Markov errors of Table 5.3 size, the rate is kept in 99-100 % of traces).
    n_blocks = min(8, n // (3 * wmax))
    step_se = float("nan")
    if n_blocks >= 4:
        size = n // n_blocks
        blocks = []
        for k in range(n_blocks):
            a = k * size  # windows of x[a : a + size]: rows a .. a + size - w
            block_rss = [
                float(r[a : a + size - w + 1].mean()) for r, w in zip(rows, widths, strict=True)
            ]
            blocks.append(_fit_parts(np.array(block_rss), design)[1])
        step_se = float(np.std(blocks, ddof=1) / np.sqrt(n_blocks))
        if step_var < 3.0 * step_se:
            step_var = 0.0
            var_white = _fit_parts(rss, design[:, :1])[0]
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
        fit_degree=degree,
    )


def derivative_weights(window: int, order: int, degree: int = 3) -> np.ndarray:
    """Weights of the ``order``-th derivative at the centre of a least-squares polynomial.

    ``d^order/dt^order`` of the polynomial of ``degree`` fitted to ``window`` equally spaced
    samples, at the window centre, is ``(w @ x) / dt^order`` with ``w = order! * pinv(V)[order]``
    and ``V`` the Vandermonde matrix of the centred sample times ``u = j - (window-1)/2``.

    Parameters
    ----------
    window : int
        Samples in the window, more than ``degree`` [-].
    order : int
        Derivative order, ``1 <= order <= degree`` [-].
    degree : int
        Polynomial degree [-].

    Returns
    -------
    numpy.ndarray
        Weights, shape ``(window,)``, oldest sample first [-]; they sum to zero.
    """
    import math

    if not (1 <= order <= degree < window):
        raise ValueError(
            f"derivative_weights needs 1 <= order <= degree < window, got order={order}, "
            f"degree={degree}, window={window}"
        )
    u = np.arange(window, dtype=float) - (window - 1) / 2.0
    V = np.vander(u, degree + 1, increasing=True)
    return np.linalg.pinv(V)[order] * math.factorial(order)


def _windowed(x: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``w @ x[k : k + len(w)]`` for every ``k``, per column: shape ``(n - len(w) + 1, d)``."""
    from scipy.signal import oaconvolve

    m = w.size
    out = np.empty((x.shape[0] - m + 1, x.shape[1]))
    for j in range(x.shape[1]):
        if m <= 32:
            out[:, j] = np.convolve(x[:, j], w[::-1], mode="valid")
        else:  # overlap-add FFT: O(n log m) for the long windows of long queues
            out[:, j] = oaconvolve(x[:, j], w[::-1], mode="valid")
    return out


def motion_power(positions, dt, window: int, noise: PositionNoise) -> tuple[float, float]:
    """Mean square of the along-track acceleration and jerk of the true motion, from the trace.

    A cubic is fitted by least squares over every ``window`` consecutive samples; its first,
    second and third derivatives at the window centre (:func:`derivative_weights`) give the
    velocity ``V``, acceleration ``A`` and jerk ``J`` estimates. ``A`` and ``J`` are projected
    onto the direction of motion, ``A . V / |V|`` (the component a speed error sees; for 1-D
    positions the value itself), and the noise's own contribution is removed:

        a2 = max(mean((A.V/|V|)^2) - Var_noise[A], 0),
        Var_noise[A] = noise.filter_variance(w_2) / dt^4,

    and likewise ``j2`` with ``w_3`` and ``dt^6``. A wider window lowers the noise of the
    estimate (as ``window^-5`` and ``window^-7``) but smooths the motion's own derivatives.

    Parameters
    ----------
    positions : array_like
        Positions, shape ``(n,)`` or ``(n, d)`` [m].
    dt : float
        Sampling interval [s].
    window : int
        Samples per cubic fit, at least 4 and at most ``n`` [-].
    noise : PositionNoise
        Noise of the trace (:func:`estimate_position_noise`).

    Returns
    -------
    a2 : float
        Mean squared along-track acceleration [(m/s^2)^2].
    j2 : float
        Mean squared along-track jerk [(m/s^3)^2].
    """
    x = _positions_matrix(positions)
    dt = check_dt(dt)
    window = int(window)
    if not 4 <= window <= x.shape[0]:
        raise ValueError(f"window must be in 4..{x.shape[0]} (samples), got {window}")
    ws = [derivative_weights(window, k) for k in (1, 2, 3)]
    V, A, J = (_windowed(x, w) / dt**k for k, w in enumerate(ws, start=1))
    if x.shape[1] == 1:
        at, jt = A[:, 0], J[:, 0]
    else:
        speed = np.linalg.norm(V, axis=1)
        moving = speed > 0
        safe = np.where(moving, speed, 1.0)
        at = np.where(moving, (A * V).sum(axis=1) / safe, np.sqrt((A * A).mean(axis=1)))
        jt = np.where(moving, (J * V).sum(axis=1) / safe, np.sqrt((J * J).mean(axis=1)))
    a2 = float(np.mean(at * at)) - noise.filter_variance(ws[1]) / dt**4
    j2 = float(np.mean(jt * jt)) - noise.filter_variance(ws[2]) / dt**6
    return max(a2, 0.0), max(j2, 0.0)


def _lag_factors(Q: int, dt: float) -> tuple[float, float]:
    """Velocity error of the queue per unit acceleration and per unit jerk [s, s^2].

    The least-squares slope over ``Q+1`` samples, expanded about the queue centre, is
    ``v_c + j dt^2 (3Q^2 + 6Q - 4) / 120`` (the ratio ``sum u^4 / sum u^2 = (3N^2 - 7)/20``
    of the centred sample ages, ``N = Q + 1``); at the newest sample the true velocity is
    ``v_c + a Q dt / 2 + j (Q dt / 2)^2 / 2``.
    """
    c = dt * dt * (3.0 * Q * Q + 6.0 * Q - 4.0) / 120.0
    return Q * dt / 2.0, c


def predicted_velocity_mse(
    positions,
    dt,
    queue_sizes,
    *,
    noise: PositionNoise | None = None,
    reference: str = "centre",
    max_window: int = 12,
    noise_degree: int = 3,
) -> np.ndarray:
    """Predicted mean squared error of the queue's velocity along the track, per queue size.

    ``MSE(Q) = Var_noise(Q) + E[b_Q^2]``: the noise part is
    :meth:`PositionNoise.velocity_variance` (white and slow parts); the model part ``b_Q`` is
    the error of the least-squares slope on the trace's own motion (:func:`_lag_factors`):

    - ``reference="centre"`` (the estimate compared at its effective time ``t_k - Q dt/2``):
      ``E[b^2] = j2 * (dt^2 (3Q^2 + 6Q - 4) / 120)^2``;
    - ``reference="newest"`` (compared at the newest sample ``t_k``):
      ``E[b^2] = a2 (Q dt / 2)^2 + j2 (dt^2 ((3Q^2 + 6Q - 4)/120 - Q^2/8))^2``
      (acceleration and jerk of a stationary motion are uncorrelated at one instant);

    with ``a2, j2`` from :func:`motion_power` over a window of ``Q + 2`` samples (at least 4):
    the motion's derivatives measured at the scale of the queue itself, wider than the queue
    so the cubic has residual degrees of freedom. Once that window outgrows the motion's own
    time scale the cubic smooths the derivatives away and the measured power falls; since a
    longer queue never follows the motion better, ``E[b_Q^2]`` is taken as the running
    maximum over ``Q' <= Q``.

    Parameters
    ----------
    positions : array_like
        Positions, shape ``(n,)`` or ``(n, d)`` [m].
    dt : float
        Sampling interval [s].
    queue_sizes : iterable of int
        Queue sizes, each in ``1..n-2`` [-].
    noise : PositionNoise, optional
        Noise estimate; default :func:`estimate_position_noise` with ``max_window`` and
        ``degree=noise_degree``.
    reference : {"centre", "newest"}
        The time the estimate is compared at.
    max_window, noise_degree : int
        Passed to :func:`estimate_position_noise` when ``noise`` is not given.

    Returns
    -------
    numpy.ndarray
        Predicted MSE per queue size [(m/s)^2].
    """
    if reference not in ("centre", "newest"):
        raise ValueError(f"reference must be 'centre' or 'newest', got {reference!r}")
    x = _positions_matrix(positions)
    dt = check_dt(dt)
    if noise is None:
        noise = estimate_position_noise(x, dt, max_window=max_window, degree=noise_degree)
    qs = [int(q) for q in queue_sizes]
    n = x.shape[0]
    if not qs or any(q < 1 or q > n - 2 for q in qs):
        raise ValueError(f"queue_sizes must be integers in 1..{n - 2}, got {list(queue_sizes)}")
    top = max(qs)
    bias2 = np.empty(top)
    for Q in range(1, top + 1):
        budget.check()  # each queue size is a pass over the trace
        a2, j2 = motion_power(x, dt, max(Q + 2, 4), noise)
        fa, fj = _lag_factors(Q, dt)
        if reference == "centre":
            bias2[Q - 1] = j2 * fj * fj
        else:
            fjn = fj - (Q * dt) ** 2 / 8.0
            bias2[Q - 1] = a2 * fa * fa + j2 * fjn * fjn
    # a longer queue never follows the motion better: once the window outgrows the motion's
    # time scale the cubic fits smooth its derivatives away, so the model error is carried as
    # the running maximum over shorter queues
    bias2 = np.maximum.accumulate(bias2)
    return np.array([noise.velocity_variance(Q) + bias2[Q - 1] for Q in qs])


def auto_queue_size(
    positions,
    dt,
    target_velocity_variance=1.0,
    *,
    max_window: int = 12,
    strict: bool = True,
    criterion: str = "variance",
    reference: str = "centre",
    max_queue: int | None = None,
    noise_degree: int | None = None,
    noise: PositionNoise | None = None,
):
    """Choose the queue size from the trace itself (Algorithm 1, generalised).

    Two criteria:

    - ``criterion="variance"`` (default, Algorithm 1's): the smallest ``Q`` with
      ``PositionNoise.velocity_variance(Q) <= target`` (the white part falls as ``Q^-3``, the
      slow part only as ``Q^-1``). It ignores the vehicle's motion: on a vehicle whose speed
      changes, a longer queue lowers the noise but adds lag and curvature error.
    - ``criterion="mse"``: the ``Q`` in ``1..max_queue`` minimising the predicted mean squared
      velocity error :func:`predicted_velocity_mse` (noise variance + model error of the
      queue on this trace's own acceleration and jerk), compared at ``reference``; no target
      is needed (``target_velocity_variance`` and ``strict`` are then unused).

    Parameters
    ----------
    positions : array_like
        Positions, shape ``(n,)`` or ``(n, d)`` [m].
    dt : float
        Sampling interval [s].
    target_velocity_variance : float
        Largest admissible variance of the velocity estimate [(m/s)^2] ("variance").
    max_window : int
        Longest local-fit window of the noise estimate [samples].
    strict : bool
        ("variance") When no ``Q < n`` meets the target: raise ``ValueError`` (True) or
        return ``Q = n - 1``, the lowest variance the trace allows (False; check
        ``noise.velocity_variance(Q)`` against the target).
    criterion : {"variance", "mse"}
        The selection rule (above).
    reference : {"centre", "newest"}
        ("mse") Time the velocity is meant for: the queue centre ``t_k - Q dt/2`` (the
        effective time of the least-squares slope) or the newest sample ``t_k``.
    max_queue : int, optional
        ("mse") Largest queue considered; default ``min(n // 4, 200)`` (at least 1).
    noise_degree : int, optional
        Degree of the local fits of the noise estimate (:func:`estimate_position_noise`);
        default 1 for "variance" (straight lines) and 3 for "mse" (cubics: the motion's
        acceleration and jerk over a window would otherwise be counted as noise).
    noise : PositionNoise, optional
        The estimate :func:`estimate_position_noise` gives for ``positions``, ``dt``,
        ``max_window`` and this degree, when the caller already has it (it is then not
        estimated again; its ``max_window``, ``fit_degree``, ``n_samples`` and ``dt_s``
        must match, else ``ValueError``).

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
    if criterion not in ("variance", "mse"):
        raise ValueError(f"criterion must be 'variance' or 'mse', got {criterion!r}")
    if reference not in ("centre", "newest"):
        raise ValueError(f"reference must be 'centre' or 'newest', got {reference!r}")
    degree = (1 if criterion == "variance" else 3) if noise_degree is None else noise_degree
    if noise is None:
        noise = estimate_position_noise(positions, dt, max_window=max_window, degree=degree)
    else:
        n_pos = _positions_matrix(positions).shape[0]
        expected = (min(max_window, n_pos // 3), degree, n_pos, check_dt(dt))
        made = (noise.max_window, noise.fit_degree, noise.n_samples, noise.dt_s)
        if made != expected:
            raise ValueError(
                f"noise: estimate made with max_window, degree, samples, dt {made}; "
                f"expected {expected}"
            )
    n = noise.n_samples
    if criterion == "mse":
        limit = n - 2
        if max_queue is None:
            max_queue = max(1, min(n // 4, 200))
        if isinstance(max_queue, bool) or not isinstance(max_queue, (int, np.integer)):
            raise ValueError(f"max_queue must be an integer in 1..{limit}, got {max_queue!r}")
        if not 1 <= max_queue <= limit:
            raise ValueError(f"max_queue must be an integer in 1..{limit}, got {max_queue!r}")
        qs = np.arange(1, int(max_queue) + 1)
        mse = predicted_velocity_mse(positions, dt, qs, noise=noise, reference=reference)
        return int(qs[int(np.argmin(mse))]), noise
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


# ------------------------------------------------------------------ reference-speed choice

_GAP_TOLERANCE = 1e-3  # relative: a time step of dt * (1 +- this) continues a segment


def _check_reference_speed(reference_speed, n: int) -> np.ndarray:
    try:
        r = np.asarray(reference_speed, dtype=float)
    except (TypeError, ValueError):
        raise ValueError("reference_speed must be a numeric one-dimensional array") from None
    if r.ndim != 1:
        raise ValueError(f"reference_speed must be one-dimensional, got shape {r.shape}")
    if r.shape[0] != n:
        raise ValueError(f"reference_speed has {r.shape[0]} samples but positions has {n}")
    if not np.all(np.isfinite(r)):
        bad = int(np.flatnonzero(~np.isfinite(r))[0])
        raise ValueError(f"reference_speed contains NaN or infinite values (first at sample {bad})")
    if np.any(r < 0):
        bad = int(np.flatnonzero(r < 0)[0])
        raise ValueError(
            f"reference_speed must be a speed over ground >= 0 [m/s]; {r[bad]!r} at sample {bad}"
        )
    return r


def _check_queue_list(qs) -> list[int]:
    try:
        items = list(qs)
    except TypeError:
        raise ValueError(f"qs must be an iterable of positive integers, got {qs!r}") from None
    if not items:
        raise ValueError("qs must be a non-empty iterable of positive integers, got none")
    out = []
    for q in items:
        if isinstance(q, bool) or not isinstance(q, (int, np.integer)) or q < 1:
            raise ValueError(f"qs must hold positive integers (queue sizes >= 1), got {q!r}")
        out.append(int(q))
    return sorted(set(out))


# Reference kernels at the queue centre: exact for cubic motion (zero second moment) and of
# the same white-noise gain sum(w^2) = 41/64 for odd and even Q (module function docstring).
_ODD_OFFSETS = np.array([-1, 0, 1, 2])  # samples about c = i - (Q + 1) // 2 (centre c + 1/2)
_ODD_KERNEL = np.array([-1.0, 9.0, 9.0, -1.0]) / 16.0  # cubic interpolation at the midpoint
_EVEN_OFFSETS = np.array([-2, -1, 0, 1, 2])  # samples about the centre sample c = i - Q / 2
_C2 = (-12.0 + np.sqrt(144.0 - 280.0 * 23.0 / 64.0)) / 140.0
_EVEN_KERNEL = np.array([_C2, -4.0 * _C2, 1.0 + 6.0 * _C2, -4.0 * _C2, _C2])


def _centre_span(Q: int) -> tuple[int, int]:
    """Samples needed before and after the newest sample ``i`` by the queue of ``Q`` and its
    centre kernel: ``(back, ahead)`` [samples]."""
    h = (Q + 1) // 2 if Q % 2 else Q // 2
    return max(Q, h + (1 if Q % 2 else 2)), max(0, 2 - h)


def _reference_at_centre(r: np.ndarray, i: np.ndarray, Q: int) -> np.ndarray:
    """The reference at the queue centre ``t_i - Q dt / 2``, by a kernel exact for a cubic
    and of white-noise gain 41/64 whatever the parity of ``Q`` [m/s]."""
    if Q % 2:
        c, offsets, kernel = i - (Q + 1) // 2, _ODD_OFFSETS, _ODD_KERNEL
    else:
        c, offsets, kernel = i - Q // 2, _EVEN_OFFSETS, _EVEN_KERNEL
    return r[c[:, None] + offsets] @ kernel


def reference_queue_size(
    positions,
    dt,
    reference_speed,
    *,
    qs=range(1, 21),
    reference: str = "centre",
    time_s=None,
    epochs=None,
) -> tuple[int, dict[int, float]]:
    """Choose the queue size by an independent speed measurement (no noise model needed).

    For each candidate ``Q`` the speed of the queue's velocity,
    ``s_Q = |velocity_series(positions, dt, Q)|`` (the norm over the axes), is compared with
    ``reference_speed`` (for instance the receiver's Doppler speed over ground, or an
    on-board wheel speed) at the time the estimate refers to, and the ``Q`` of least RMS
    difference is returned (the smallest ``Q`` on a tie)::

        Q* = argmin_Q  mean_i (s_Q,i - r~_Q,i)^2

    over the epochs ``i`` where every candidate's full queue exists (``i >= max(qs)`` within
    one gap-free run of samples) and the reference samples its centre kernel needs (for
    ``Q <= 2`` one sample after ``t_i``), the same epochs for every ``Q``.

    **Why it lands on the best Q.** Write the reference as ``r = v + d`` and the estimate as
    ``s_Q = v + e_Q`` (``v`` the true speed). If the reference error ``d`` is independent of
    the estimate error ``e_Q`` (which comes from the position errors) and has zero mean,

        E[(s_Q - r)^2] = E[e_Q^2] + E[d^2] = MSE(Q) + var(d),

    and ``var(d)`` does not depend on ``Q``: the minimiser is the MSE-optimal queue, noise
    against lag, with no model of either. A correlation between ``d`` and the position error
    (a receiver that derives its speed from the same positions) breaks this.

    **Same reference noise and no smoothing error, for every Q.** At the queue centre
    ``t_i - Q dt / 2`` the reference is needed between two samples for odd ``Q``. Linear
    interpolation (the mean of the two neighbours) would halve a white reference noise for
    odd ``Q`` only and favour odd queues by ``var(d) / 2`` (0.008 (m/s)^2 on a phone with
    0.13 m/s Doppler noise, as large as the MSE differences near the optimum); it would also
    smooth the reference like the estimate, an error ``r'' dt^2 / 8`` correlated with the
    estimate's own lag error ``f_Q r''`` (below), which hides part of the lag of long queues.
    So the reference at the centre ``r~`` is a kernel exact for cubics (zero second moment)
    with the same white-noise gain ``sum(w^2) = 41/64`` for both parities:
    ``(-1, 9, 9, -1) / 16`` on the four samples around the centre (cubic interpolation) for
    odd ``Q``; ``(c2, -4 c2, 1 + 6 c2, -4 c2, c2)``, ``c2 = (-12 + sqrt(43.375)) / 140
    = -0.0387``, on the five samples about the centre sample for even ``Q``. The criterion is
    then ``MSE(Q) + (41/64) var(d)`` for a white reference error, whatever ``Q``.
    ``reference="newest"`` compares at the newest sample ``t_i`` itself (no kernel).

    **A reference biased by a constant factor**, ``r = c v + d``, gives

        E[(s_Q - r)^2] = MSE(Q) + 2 (1 - c) E[e_Q v] + (1 - c)^2 E[v^2] + var(d),

    so the choice minimises ``MSE(Q) + 2 (1 - c) E[e_Q v]`` instead. In the plane,
    ``e_Q ~ n_par + n_perp^2 / (2 v) + b_Q`` (velocity noise along and across the track,
    model error ``b_Q``), so ``E[e_Q v] ~ sigma_Q^2 / 2 + E[b_Q v]`` with ``sigma_Q^2`` the
    velocity noise variance per axis; at the centre ``b_Q = f_Q j``,
    ``f_Q = dt^2 (3 Q^2 + 6 Q - 4) / 120`` and, for a stationary motion,
    ``E[j v] = -E[a^2]``. The criterion becomes about

        (2 - c) sigma_Q^2 + f_Q^2 E[j^2] - 2 (1 - c) f_Q E[a^2]:

    a reference reading low (``c < 1``) weighs the noise more and rewards the lag term, both
    towards longer queues; one reading high, towards shorter. With the white part alone
    (``sigma_Q^2 ~ Q^-3``, ``f_Q^2 ~ Q^4``) the noise weight moves the optimum as
    ``(2 - c)^(1/7)``, under 1 % for ``|1 - c| <= 5 %``; the ``E[a^2]`` term is of relative
    size ``2 |1 - c| E[a^2] / (f_Q E[j^2])`` against the lag term and dominates on smooth
    drives. Measured on simulated 1 Hz drives (tests): with ``c = 0.95`` or ``1.05`` the
    choice is the minimiser of ``MSE(Q) + 2 (1 - c) E[e_Q v]``, one queue longer (low
    reference) or shorter (high) than the best at most, at a true RMSE up to 7 % above it.
    A constant offset ``r = v + b`` adds ``-2 b E[e_Q]``, with ``E[e_Q] ~ E[sigma_Q^2 / (2 v)]``
    the norm's noise bias: small unless the vehicle is often near standstill.

    Parameters
    ----------
    positions : array_like
        Positions, shape ``(n,)`` or ``(n, d)`` (each column one axis, e.g. East and North),
        oldest first, sampled every ``dt`` (except at the gaps of ``time_s``) [m].
    dt : float
        Sampling interval [s].
    reference_speed : array_like
        Independent speed measurement at the same sample times, shape ``(n,)``, each
        ``>= 0`` [m/s].
    qs : iterable of int
        Candidate queue sizes, each ``>= 1`` [-].
    reference : {"centre", "newest"}
        Time each estimate is compared at: its effective time, the queue centre
        ``t_i - Q dt / 2`` (the least-squares slope's, where it has no lag), or the newest
        sample ``t_i``.
    time_s : array_like, optional
        Sample times, shape ``(n,)``, strictly increasing [s]. Steps other than ``dt``
        (within 0.1 %) are gaps: each gap-free run is processed on its own and no queue
        straddles a gap. Default: no gaps.
    epochs : array_like of bool, optional
        Shape ``(n,)``: epochs that may be scored (e.g. inside another record's span); only
        these, among the epochs with every candidate's full queue, are used.

    Returns
    -------
    Q : int
        The chosen queue size [-].
    rms_by_q : dict of int to float
        RMS difference between each candidate's speed and the reference [m/s].

    Raises
    ------
    ValueError
        For a bad ``positions`` / ``dt`` / ``reference_speed`` (length, NaN, a negative
        speed), empty ``qs`` or a queue below 1, a bad ``reference``, ``time_s`` or
        ``epochs``, or when no epoch has the full queue of ``max(qs)``.
    """
    x = _positions_matrix(positions)
    dt = check_dt(dt)
    n = x.shape[0]
    r = _check_reference_speed(reference_speed, n)
    q_list = _check_queue_list(qs)
    if reference not in ("centre", "newest"):
        raise ValueError(f"reference must be 'centre' or 'newest', got {reference!r}")
    if time_s is None:
        cuts = np.empty(0, dtype=int)
    else:
        from .velocity import check_times

        t = check_times(time_s, n)
        cuts = np.flatnonzero(np.abs(np.diff(t) - dt) > _GAP_TOLERANCE * dt) + 1
    if epochs is None:
        allowed = np.ones(n, dtype=bool)
    else:
        allowed = np.asarray(epochs)
        if allowed.dtype != bool or allowed.shape != (n,):
            raise ValueError(
                f"epochs must be a boolean array of shape ({n},), got dtype {allowed.dtype} "
                f"and shape {allowed.shape}"
            )
    top = q_list[-1]
    if reference == "centre":
        spans = [_centre_span(Q) for Q in q_list]
        back, ahead = max(b for b, _ in spans), max(a for _, a in spans)
    else:
        back, ahead = top, 0
    need = back + ahead + 1
    segments = [s for s in np.split(np.arange(n), cuts) if s.size >= need]
    if not segments:
        raise ValueError(
            f"positions has no run of {need} gap-free samples (n = {n}): the largest queue "
            f"max(qs) = {top} and the reference kernel need at least {need}"
        )
    sq = dict.fromkeys(q_list, 0.0)
    count = 0
    for s in segments:
        i = np.arange(back, s.size - ahead)
        i = i[allowed[s][i]]
        if i.size == 0:
            continue
        count += i.size
        rs = r[s]
        for Q in q_list:
            budget.check()
            v = velocity_series(x[s], dt, Q)[i]
            speed = np.sqrt(np.einsum("ij,ij->i", v, v))
            ref = rs[i] if reference == "newest" else _reference_at_centre(rs, i, Q)
            diff = speed - ref
            sq[Q] += float(diff @ diff)
    if count == 0:
        raise ValueError("epochs leaves no epoch with the full queue of max(qs) to score")
    rms_by_q = {Q: float(np.sqrt(sq[Q] / count)) for Q in q_list}
    best = min(q_list, key=lambda q: (rms_by_q[q], q))
    return best, rms_by_q
