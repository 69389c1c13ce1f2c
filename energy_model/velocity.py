"""Velocity from a queue of position samples: the optimal weighted backward difference.

Thesis Eq. 3.6-3.38 and Algorithm 1; method.md section 3-4.
"""

from __future__ import annotations

import numpy as np


def _check_queue(Q) -> int:
    if isinstance(Q, bool) or not isinstance(Q, (int, np.integer)):
        raise ValueError(f"Q must be a positive integer, got {Q!r}")
    if Q < 1:
        raise ValueError(f"Q must be a positive integer, got {Q!r}")
    return int(Q)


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
        Weights, shape ``(Q+1,)``, newest sample first; ``vh = Phi @ X / dt``.
    """
    Q = _check_queue(Q)
    k = np.arange(Q + 1, dtype=float)
    return (Q / 2.0 - k) * 12.0 / (Q * (Q + 1.0) * (Q + 2.0))


def weights_variance_factor(Q: int) -> float:
    """``Phi^T Phi = 12 / (Q(Q+1)(Q+2))`` (Eq. 3.38) [-]."""
    Q = _check_queue(Q)
    return 12.0 / (Q * (Q + 1.0) * (Q + 2.0))


def queue_size(sigma_x, dt, target_velocity_variance=1.0) -> int:
    """Smallest queue size whose velocity variance meets a target (Algorithm 1).

    Increases Q from 1 while ``sigma_x^2 * Phi^T Phi / dt^2 > target``.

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
    sigma_x = float(sigma_x)
    dt = float(dt)
    target = float(target_velocity_variance)
    if not np.isfinite(sigma_x) or sigma_x < 0:
        raise ValueError(f"sigma_x must be a finite non-negative number, got {sigma_x!r}")
    if not np.isfinite(dt) or dt <= 0:
        raise ValueError(f"dt must be a finite positive number, got {dt!r}")
    if not np.isfinite(target) or target <= 0:
        raise ValueError(
            f"target_velocity_variance must be a finite positive number, got {target!r}"
        )
    bound = dt * dt * target / (sigma_x * sigma_x) if sigma_x > 0 else np.inf
    # Closed form: Q(Q+1)(Q+2) >= 12 / bound; start from the real cube root and correct.
    if not np.isfinite(bound):
        return 1
    need = 12.0 / bound
    Q = max(1, int(np.floor(np.cbrt(need))) - 1)
    while Q * (Q + 1.0) * (Q + 2.0) < need:
        Q += 1
    while Q > 1 and (Q - 1) * Q * (Q + 1.0) >= need:
        Q -= 1
    return Q
