"""From positions to power: IPC series, average power over a path and the accuracy of Eq. 5.1.

The instantaneous power consumption (IPC) is Eq. 3.2 evaluated at each speed estimate; its
time-weighted mean over a path is the average power the thesis scores (Eq. 5.1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .statistics import unbiased_power
from .tractive import TractiveModel
from .velocity import (
    check_dt,
    check_positions,
    check_queue,
    check_sigma,
    queue_size,
    velocity_series,
    velocity_std,
)

__all__ = [
    "PowerEstimate",
    "ipc_series",
    "average_power",
    "power_from_positions",
    "accuracy_pct",
    "METHODS",
]

METHODS = ("proposed", "two_point", "unbiased")
"""Estimation methods of :func:`power_from_positions`."""


def _model(model) -> TractiveModel:
    if not isinstance(model, TractiveModel):
        raise ValueError(f"model must be a TractiveModel, got {type(model).__name__}")
    return model


def ipc_series(model, speed) -> np.ndarray:
    """Instantaneous power consumption: Eq. 3.2 at each speed sample.

    Parameters
    ----------
    model : TractiveModel
        Tractive model.
    speed : array_like
        Speed series [m/s], finite.

    Returns
    -------
    numpy.ndarray or float
        Power [W], same shape as ``speed``.
    """
    m = _model(model)
    v = np.asarray(speed, dtype=float)
    if not np.all(np.isfinite(v)):
        raise ValueError("speed contains NaN or infinite values")
    return m.power(v)


def average_power(power_w, time_s=None) -> float:
    """Mean power over a path.

    Without times, the arithmetic mean (uniform sampling). With times, the time-weighted
    mean ``integral(P dt) / (t_end - t_0)`` by the trapezoidal rule, so irregular sampling
    does not over-weight dense stretches.

    Parameters
    ----------
    power_w : array_like
        Power series, shape ``(n,)`` [W].
    time_s : array_like, optional
        Sample times, shape ``(n,)``, strictly increasing [s].

    Returns
    -------
    float
        Average power [W].
    """
    p = np.asarray(power_w, dtype=float)
    if p.ndim != 1 or p.shape[0] < 1:
        raise ValueError(f"power_w must be a non-empty one-dimensional array, got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError("power_w contains NaN or infinite values")
    if time_s is None:
        return float(p.mean())
    t = np.asarray(time_s, dtype=float)
    if t.shape != p.shape:
        raise ValueError(f"time_s has shape {t.shape} but power_w has shape {p.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError("time_s contains NaN or infinite values")
    if p.shape[0] < 2:
        raise ValueError("time_s: a time-weighted mean needs at least two samples")
    dtv = np.diff(t)
    if np.any(dtv <= 0):
        bad = int(np.flatnonzero(dtv <= 0)[0]) + 1
        raise ValueError(f"time_s must be strictly increasing (unsorted or repeated at {bad})")
    energy = float(np.sum(0.5 * (p[1:] + p[:-1]) * dtv))
    return energy / float(t[-1] - t[0])


@dataclass(frozen=True)
class PowerEstimate:
    """Result of :func:`power_from_positions`.

    Parameters
    ----------
    speed_mps : numpy.ndarray
        Speed estimate per sample [m/s] (signed along the direction of travel for 1-D input,
        the norm of the velocity for ``(n, d)`` input).
    power_w : numpy.ndarray
        Power estimate per sample [W].
    average_power_w : float
        Mean of ``power_w`` over the path [W].
    Q : int
        Queue size used [-].
    method : str
        ``"proposed"``, ``"two_point"`` or ``"unbiased"``.
    sigma_v_mps : float or None
        Standard deviation of the speed estimate implied by ``sigma_x`` and ``Q`` [m/s],
        when ``sigma_x`` was given.
    """

    speed_mps: np.ndarray
    power_w: np.ndarray
    average_power_w: float
    Q: int
    method: str
    sigma_v_mps: float | None = None


def power_from_positions(
    model, positions, dt, Q=None, *, method="proposed", sigma_x=None
) -> PowerEstimate:
    """Power consumption from a uniformly sampled position series.

    Speed by the optimal weights (:func:`~energy_model.velocity.velocity_series`, Eq. 3.37),
    then Eq. 3.2 per sample, then the mean. Methods:

    - ``"proposed"``: queue size ``Q``, or Algorithm 1 on ``sigma_x`` when ``Q`` is None.
    - ``"two_point"``: the thesis baseline, ``Q = 1`` (a given ``Q`` other than 1 is an error).
    - ``"unbiased"``: as proposed, with the Hermite-corrected power
      (:func:`energy_model.statistics.unbiased_power`) for the speed-estimate std
      ``sigma_v = sigma_x*sqrt(Phi^T Phi)/dt``; needs ``sigma_x`` and 1-D positions.

    A 1-D series is distance along the direction of travel; if it decreases overall
    (an arbitrary sign from a principal-component projection) it is flipped, so the speed is
    positive on average. For ``(n, d)`` positions the speed is the norm of the per-axis
    velocity (biased upward under noise; see the GNSS preprocessing for a corrected norm).

    Parameters
    ----------
    model : TractiveModel
        Tractive model.
    positions : array_like
        Positions, shape ``(n,)`` or ``(n, d)`` [m].
    dt : float
        Sampling interval [s].
    Q : int, optional
        Queue size [-].
    method : str
        One of :data:`METHODS`.
    sigma_x : float, optional
        Standard deviation of the position error [m].

    Returns
    -------
    PowerEstimate
    """
    m = _model(model)
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    dt = check_dt(dt)
    sx = None if sigma_x is None else check_sigma(sigma_x)
    if method == "two_point":
        if Q is not None and check_queue(Q) != 1:
            raise ValueError(f"Q must be 1 (or omitted) for method 'two_point', got {Q!r}")
        Q = 1
    elif Q is None:
        if sx is None:
            raise ValueError(f"Q or sigma_x is required for method {method!r}")
        Q = queue_size(sx, dt)
    Q = check_queue(Q)
    x = check_positions(positions, Q)
    if method == "unbiased":
        if sx is None:
            raise ValueError("sigma_x is required for method 'unbiased'")
        if x.ndim != 1:
            raise ValueError(
                "positions must be one-dimensional for method 'unbiased' "
                "(project onto the direction of travel first)"
            )
    vel = velocity_series(x, dt, Q)
    if x.ndim == 1:
        speed = -vel if x[-1] < x[0] else vel
    else:
        speed = np.sqrt(np.sum(vel * vel, axis=1))
    sigma_v = None if sx is None else velocity_std(sx, dt, Q)
    if method == "unbiased":
        power = np.asarray(unbiased_power(m, speed, sigma_v), dtype=float)
    else:
        power = np.asarray(m.power(speed), dtype=float)
    return PowerEstimate(
        speed_mps=speed,
        power_w=power,
        average_power_w=float(power.mean()),
        Q=Q,
        method=method,
        sigma_v_mps=sigma_v,
    )


def accuracy_pct(estimate, truth):
    """Accuracy of an estimate, Eq. 5.1: ``(1 - |est - truth| / |truth|) * 100`` [%].

    For a positive ``truth`` this is exactly Eq. 5.1; the absolute value in the denominator
    extends it to a negative truth (net regeneration). It can be negative for estimates off by
    more than 100 %.

    Parameters
    ----------
    estimate : array_like
        Estimated value (power [W] or energy [Wh]).
    truth : array_like
        True value, same unit, non-zero and finite.

    Returns
    -------
    numpy.ndarray or float
        Accuracy [%], broadcast shape.
    """
    e = np.asarray(estimate, dtype=float)
    t = np.asarray(truth, dtype=float)
    if not np.all(np.isfinite(e)):
        raise ValueError("estimate contains NaN or infinite values")
    if not np.all(np.isfinite(t)):
        raise ValueError("truth contains NaN or infinite values")
    if np.any(t == 0):
        raise ValueError("truth must be non-zero (Eq. 5.1 divides by it)")
    try:
        acc = (1.0 - np.abs(e - t) / np.abs(t)) * 100.0
    except ValueError:
        raise ValueError(
            f"estimate (shape {e.shape}) and truth (shape {t.shape}) do not broadcast"
        ) from None
    return acc if acc.ndim else float(acc)
