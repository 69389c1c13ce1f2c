"""Bias and variance of the instantaneous power estimate, and an unbiased estimator.

Thesis Eq. 3.3-3.5. The speed estimate is ``vh = v + g`` with
``g ~ N(0, s^2)``. Expanding Eq. 3.2 and using the Gaussian moments ``E[g^p] = s^p (p-1)!!``
(even ``p``, zero for odd ``p``) gives closed forms for the bias and the variance of
``P(vh)``; the variance has an ``s^8`` term the thesis omits.

All functions broadcast over ``speed`` and ``sigma_v`` arrays (numpy broadcasting rules) and
return a float for scalar inputs.
"""

from __future__ import annotations

import numpy as np

from .tractive import TractiveModel

__all__ = ["power_bias", "power_variance", "unbiased_power", "power_polynomial"]


def _model(model) -> TractiveModel:
    if not isinstance(model, TractiveModel):
        raise ValueError(f"model must be a TractiveModel, got {type(model).__name__}")
    return model


def _array(name: str, value) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number or numeric array") from None
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return a


def _sigma(sigma_v) -> np.ndarray:
    s = _array("sigma_v", sigma_v)
    if np.any(s < 0):
        raise ValueError("sigma_v must be non-negative (a standard deviation [m/s])")
    return s


def _out(a: np.ndarray):
    return a if a.ndim else float(a)


def _broadcast(speed: np.ndarray, s: np.ndarray) -> None:
    try:
        np.broadcast_shapes(speed.shape, s.shape)
    except ValueError:
        raise ValueError(
            f"speed (shape {speed.shape}) and sigma_v (shape {s.shape}) do not broadcast"
        ) from None


def power_polynomial(model) -> np.ndarray:
    """Coefficients of Eq. 3.2 as a polynomial in speed, lowest power first.

    ``P(v) = Km*Kt^2 + Kt*v + 2*Km*Kv*Kt*v^2 + Kv*v^3 + Km*Kv^2*v^4``.

    Parameters
    ----------
    model : TractiveModel
        Tractive model.

    Returns
    -------
    numpy.ndarray
        ``[a0, a1, a2, a3, a4]`` [W, W s/m, W s^2/m^2, W s^3/m^3, W s^4/m^4].
    """
    m = _model(model)
    km, kv, kt = m.Km, m.Kv, m.Kt
    return np.array([km * kt * kt, kt, 2 * km * kv * kt, kv, km * kv * kv])


def power_bias(model, speed, sigma_v):
    """Bias of the power estimate for a Gaussian speed error (Eq. 3.4).

    ``B = E[P(v + g)] - P(v) = Kv*s^2*(Km*Kv*(6*v^2 + 3*s^2) + 3*v + 2*Km*Kt)``,
    ``g ~ N(0, s^2)``.

    Parameters
    ----------
    model : TractiveModel
        Tractive model (Eq. 3.2).
    speed : array_like
        True speed ``v`` [m/s].
    sigma_v : array_like
        Standard deviation ``s`` of the speed estimate [m/s], non-negative.

    Returns
    -------
    numpy.ndarray or float
        Bias [W], broadcast shape of ``speed`` and ``sigma_v``.
    """
    m = _model(model)
    v = _array("speed", speed)
    s = _sigma(sigma_v)
    _broadcast(v, s)
    km, kv, kt = m.Km, m.Kv, m.Kt
    s2 = s * s
    return _out(kv * s2 * (km * kv * (6 * v * v + 3 * s2) + 3 * v + 2 * km * kt))


def power_variance(model, speed, sigma_v):
    """Variance of the power estimate for a Gaussian speed error (Eq. 3.5, with the s^8 term).

    ``Var[P(v + g)] = c1*s^2 + c2*s^4 + c3*s^6 + c4*s^8`` with (the thesis prints the first
    three terms; tests/energy_model/test_statistics.py checks all four by Monte Carlo)::

        c1 = (4*Km*Kv^2*v^3 + 3*Kv*v^2 + 4*Km*Kv*Kt*v + Kt)^2        (= P'(v)^2)
        c2 = 2*Kv*(84*Km^2*Kv^3*v^4 + 72*Km^2*Kv^2*Kt*v^2 + 4*Km^2*Kv*Kt^2
                   + 84*Km*Kv^2*v^3 + 36*Km*Kv*Kt*v + 18*Kv*v^2 + 3*Kt)
        c3 = 3*Kv^2*(128*Km^2*Kv^2*v^2 + 16*Km^2*Kv*Kt + 64*Km*Kv*v + 5)
        c4 = 96*Km^2*Kv^4

    Parameters
    ----------
    model : TractiveModel
        Tractive model (Eq. 3.2).
    speed : array_like
        True speed ``v`` [m/s].
    sigma_v : array_like
        Standard deviation ``s`` of the speed estimate [m/s], non-negative.

    Returns
    -------
    numpy.ndarray or float
        Variance [W^2], broadcast shape of ``speed`` and ``sigma_v``.
    """
    m = _model(model)
    v = _array("speed", speed)
    s = _sigma(sigma_v)
    _broadcast(v, s)
    km, kv, kt = m.Km, m.Kv, m.Kt
    v2 = v * v
    c1 = (4 * km * kv * kv * v2 * v + 3 * kv * v2 + 4 * km * kv * kt * v + kt) ** 2
    c2 = (
        2
        * kv
        * (
            84 * km * km * kv**3 * v2 * v2
            + 72 * km * km * kv * kv * kt * v2
            + 4 * km * km * kv * kt * kt
            + 84 * km * kv * kv * v2 * v
            + 36 * km * kv * kt * v
            + 18 * kv * v2
            + 3 * kt
        )
    )
    c3 = (
        3 * kv * kv * (128 * km * km * kv * kv * v2 + 16 * km * km * kv * kt + 64 * km * kv * v + 5)
    )
    c4 = 96 * km * km * kv**4
    s2 = s * s
    return _out(s2 * (c1 + s2 * (c2 + s2 * (c3 + s2 * c4))))


def unbiased_power(model, speed_estimate, sigma_v):
    """Unbiased power estimate from a Gaussian speed estimate (Hermite correction).

    Each power of the estimate ``vh`` in Eq. 3.2 is replaced by its Hermite correction,
    ``v^2 -> vh^2 - s^2``, ``v^3 -> vh^3 - 3*s^2*vh``, ``v^4 -> vh^4 - 6*s^2*vh^2 + 3*s^4``,
    so that ``E[unbiased_power(vh)] = P(v)`` exactly when ``vh ~ N(v, s^2)`` (not in the
    thesis; tests/energy_model/test_statistics.py checks the mean by Monte Carlo)::

        P_u = Km*Kv^2*(vh^4 - 6 s^2 vh^2 + 3 s^4) + 2*Km*Kv*Kt*(vh^2 - s^2) + Km*Kt^2
              + Kv*(vh^3 - 3 s^2 vh) + Kt*vh

    Parameters
    ----------
    model : TractiveModel
        Tractive model (Eq. 3.2).
    speed_estimate : array_like
        Speed estimate ``vh`` (signed, along the direction of travel) [m/s].
    sigma_v : array_like
        Standard deviation ``s`` of the speed estimate [m/s], non-negative.

    Returns
    -------
    numpy.ndarray or float
        Unbiased power estimate [W], broadcast shape of the inputs. Individual values may be
        below ``P(vh)``, or negative, even where the true power is positive: only the mean is
        exact.
    """
    m = _model(model)
    vh = _array("speed_estimate", speed_estimate)
    s = _sigma(sigma_v)
    _broadcast(vh, s)
    km, kv, kt = m.Km, m.Kv, m.Kt
    s2 = s * s
    v2 = vh * vh
    h2 = v2 - s2
    h3 = vh * (v2 - 3 * s2)
    h4 = v2 * v2 - 6 * s2 * v2 + 3 * s2 * s2
    return _out(km * kv * kv * h4 + 2 * km * kv * kt * h2 + km * kt * kt + kv * h3 + kt * vh)
