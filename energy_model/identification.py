"""Identification of the tractive-model parameters from per-trial means (thesis Ch. 4-5).

Shared ``Km`` and ``Kv`` and one ``Kt`` per terrain are fitted by non-linear least squares
(``scipy.optimize.least_squares``, bounds ``Km, Kv >= 0``) to the (mean speed, mean power) of
each trial, Eq. 3.2 (thesis chapter 4)::

    r_i = (P(v_i; Km, Kv, Kt[terrain_i]) - p_i) / w_i

with ``w_i = 1`` or the given standard deviation of ``p_i``. Confidence intervals are Wald
intervals from the Jacobian at the optimum, ``cov = s^2 (J^T J)^{-1}`` with the residual
variance ``s^2 = sum(r^2) / (n - p)`` (or ``s^2 = 1`` with ``absolute_sigma``), and Student's
t quantile with ``n - p`` degrees of freedom.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .tractive import TractiveModel

__all__ = ["IdentificationError", "IdentificationResult", "identify_parameters"]


class IdentificationError(ValueError):
    """The parameter fit failed; ``optimizer_message`` holds what the optimiser said."""

    def __init__(self, message: str, optimizer_message: str = "") -> None:
        super().__init__(message if not optimizer_message else f"{message}: {optimizer_message}")
        self.optimizer_message = optimizer_message


@dataclass(frozen=True)
class IdentificationResult:
    """Fitted tractive-model parameters.

    Parameters
    ----------
    Km : float
        Copper-loss coefficient [W/N^2].
    Kv : float
        Aerodynamic coefficient [N s^2/m^2].
    Kt : dict of str to float
        Rolling-and-grade coefficient per terrain [N].
    residuals_w : numpy.ndarray
        Model minus measured mean power per trial, in input order [W].
    rmse_w : float
        Root mean square of ``residuals_w`` [W].
    confidence_intervals : dict of str to (float, float)
        Confidence interval per parameter (``"Km"``, ``"Kv"``, ``"Kt[<terrain>]"``), clipped at
        the bound 0 for ``Km`` and ``Kv`` [parameter units].
    covariance : numpy.ndarray
        Covariance of the parameters in the order of ``parameter_names``.
    parameter_names : tuple of str
        Parameter names in vector order.
    message : str
        Optimiser message, with notes on active bounds.
    standard_errors : dict of str to float
        Square roots of the covariance diagonal [parameter units].
    dof : int
        Residual degrees of freedom, trials minus parameters [-].
    confidence : float
        Coverage of the intervals [-].
    """

    Km: float
    Kv: float
    Kt: dict
    residuals_w: np.ndarray
    rmse_w: float
    confidence_intervals: dict
    covariance: np.ndarray
    parameter_names: tuple
    message: str
    standard_errors: dict = field(default_factory=dict)
    dof: int = 0
    confidence: float = 0.95

    @property
    def terrains(self) -> tuple:
        """Terrain labels, in order of first appearance."""
        return tuple(self.Kt)

    @property
    def parameters(self) -> dict:
        """All parameters by name, in ``parameter_names`` order."""
        values = [self.Km, self.Kv, *self.Kt.values()]
        return dict(zip(self.parameter_names, values, strict=True))

    def model(self, terrain) -> TractiveModel:
        """The tractive model on one terrain.

        Parameters
        ----------
        terrain : str
            Terrain label used in the fit.

        Returns
        -------
        TractiveModel
        """
        key = str(terrain)
        if key not in self.Kt:
            raise ValueError(f"terrain {terrain!r} was not in the fit; known: {sorted(self.Kt)}")
        return TractiveModel(Km=self.Km, Kv=self.Kv, Kt=self.Kt[key])

    def vehicle(self, *, mass_kg, drivetrain_efficiency, **fields):
        """The identified ``Km``, ``Kv`` and ``Kt`` per terrain as a vehicle.

        What the trials cannot identify is given: ``mass_kg`` [kg], ``drivetrain_efficiency``
        [-], and optionally any other field of :class:`~energy_model.vehicle.Vehicle`
        (``regen_efficiency``, ``auxiliary_power_w``, ``cruise_speed_mps``, ``battery``,
        ``name``); their defaults are the vehicle's.

        Returns
        -------
        energy_model.vehicle.Vehicle

        Raises
        ------
        energy_model.vehicle.VehicleError
            A field is out of bounds (an identified ``Kt`` below 0 included).
        """
        from .vehicle import parse_vehicle

        clash = sorted({"Km", "Kv", "Kt"} & set(fields))
        if clash:
            raise ValueError(f"{', '.join(clash)} come from the fit; do not give them")
        return parse_vehicle(
            {
                "Km": float(self.Km),
                "Kv": float(self.Kv),
                "Kt": {str(k): float(v) for k, v in self.Kt.items()},
                "mass_kg": mass_kg,
                "drivetrain_efficiency": drivetrain_efficiency,
                **fields,
            }
        )


def _vector(name: str, values) -> np.ndarray:
    try:
        a = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a numeric one-dimensional array") from None
    if a.ndim != 1:
        raise ValueError(f"{name} must be one-dimensional, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        bad = int(np.flatnonzero(~np.isfinite(a))[0])
        raise ValueError(f"{name} contains NaN or infinite values (first at trial {bad})")
    return a


def _residual_parts(x, v, idx):
    km, kv = x[0], x[1]
    kt = x[2:][idx]
    f = kv * v * v + kt
    p = km * f * f + f * v
    return p, f


def _jacobian(x, v, idx, n_terrain):
    km = x[0]
    _, f = _residual_parts(x, v, idx)
    g = 2 * km * f + v  # dP/dF
    J = np.zeros((v.shape[0], 2 + n_terrain))
    J[:, 0] = f * f
    J[:, 1] = g * v * v
    J[np.arange(v.shape[0]), 2 + idx] = g
    return J


def _initial_guesses(v, p, idx, n_terrain, initial, labels):
    if initial is not None:
        if isinstance(initial, TractiveModel):
            x0 = [initial.Km, initial.Kv] + [initial.Kt] * n_terrain
        else:
            try:
                km0 = float(initial["Km"])
                kv0 = float(initial["Kv"])
                kt = initial["Kt"]
                if isinstance(kt, dict):
                    kts = [float(kt[t]) for t in labels]
                else:
                    kts = [float(kt)] * n_terrain
            except (KeyError, TypeError, ValueError) as exc:
                raise ValueError(
                    "initial must be a TractiveModel or a dict with 'Km', 'Kv' and 'Kt' "
                    f"(a number or a dict by terrain): {exc}"
                ) from None
            x0 = [km0, kv0, *kts]
        x0 = np.asarray(x0, dtype=float)
        if not np.all(np.isfinite(x0)):
            raise ValueError("initial contains NaN or infinite values")
        return [x0]
    # Linear fit with Km = 0: p = Kv*v^3 + Kt_j*v.
    M = np.zeros((v.shape[0], 1 + n_terrain))
    M[:, 0] = v**3
    M[np.arange(v.shape[0]), 1 + idx] = v
    coef, *_ = np.linalg.lstsq(M, p, rcond=None)
    kv_lin = max(float(coef[0]), 0.0)
    kt_lin = coef[1:]
    guesses = []
    moving = v > 0
    ratio = (
        float(np.mean(v[moving] ** 2 / np.maximum(np.abs(p[moving]), 1e-12)))
        if moving.any()
        else 1.0
    )
    for frac in (0.0, 0.25, 0.5, 0.75):
        km0 = frac * ratio / (1 - frac) ** 2 if frac else 0.0
        guesses.append(np.concatenate([[km0, (1 - frac) * kv_lin], (1 - frac) * kt_lin]))
    return guesses


def identify_parameters(
    mean_speed_mps,
    mean_power_w,
    terrain,
    *,
    initial=None,
    power_std_w=None,
    absolute_sigma: bool = False,
    confidence: float = 0.95,
    max_nfev: int = 2000,
) -> IdentificationResult:
    """Fit shared ``Km``, ``Kv`` and a ``Kt`` per terrain to per-trial means (Eq. 3.2).

    Parameters
    ----------
    mean_speed_mps : array_like
        Mean speed of each trial, shape ``(n,)``, non-negative [m/s].
    mean_power_w : array_like
        Mean electrical power of each trial, shape ``(n,)`` [W].
    terrain : sequence of str
        Terrain label of each trial, length ``n``.
    initial : TractiveModel or dict, optional
        Starting point: ``{"Km": .., "Kv": .., "Kt": number or {terrain: number}}``. Without
        it, several starts derived from a linear fit with ``Km = 0`` are tried and the best
        fit kept.
    power_std_w : array_like, optional
        Standard deviation of each mean power, shape ``(n,)``, positive [W]; residuals are
        weighted by its inverse.
    absolute_sigma : bool
        Take ``power_std_w`` as absolute (covariance not rescaled by the residual variance).
    confidence : float
        Coverage of the confidence intervals, in (0, 1) [-].
    max_nfev : int
        Largest number of residual evaluations per start of the optimiser [-].

    Returns
    -------
    IdentificationResult

    Raises
    ------
    ValueError
        For inputs of different lengths, NaN, negative speeds, or fewer trials than
        parameters (``2 + number of terrains``).
    IdentificationError
        If the optimiser fails or the parameters are not identifiable from the trials
        (singular Jacobian, e.g. a single speed per terrain).
    """
    import scipy.optimize
    import scipy.stats

    v = _vector("mean_speed_mps", mean_speed_mps)
    p = _vector("mean_power_w", mean_power_w)
    n = v.shape[0]
    if p.shape[0] != n:
        raise ValueError(
            f"mean_power_w has {p.shape[0]} trials but mean_speed_mps has {n}; lengths differ"
        )
    if np.any(v < 0):
        raise ValueError("mean_speed_mps must be non-negative")
    if isinstance(terrain, str):
        raise ValueError("terrain must be a sequence of labels, one per trial, not one string")
    try:
        labels_in = [str(t) for t in terrain]
    except TypeError:
        raise ValueError("terrain must be a sequence of labels, one per trial") from None
    if len(labels_in) != n:
        raise ValueError(f"terrain has {len(labels_in)} labels but mean_speed_mps has {n} trials")
    labels = list(dict.fromkeys(labels_in))
    idx = np.array([labels.index(t) for t in labels_in], dtype=int)
    n_terrain = len(labels)
    n_par = 2 + n_terrain
    if n < n_par:
        raise ValueError(
            f"mean_speed_mps: {n} trials are fewer than the {n_par} parameters "
            f"(Km, Kv and Kt for {n_terrain} terrains)"
        )
    if power_std_w is None:
        w = np.ones(n)
    else:
        w = _vector("power_std_w", power_std_w)
        if w.shape[0] != n:
            raise ValueError(f"power_std_w has {w.shape[0]} values but there are {n} trials")
        if np.any(w <= 0):
            raise ValueError("power_std_w must be positive")
    if isinstance(max_nfev, bool) or not isinstance(max_nfev, (int, np.integer)) or max_nfev < 1:
        raise ValueError(f"max_nfev must be a positive integer, got {max_nfev!r}")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")

    def fun(x):
        return (_residual_parts(x, v, idx)[0] - p) / w

    def jac(x):
        return _jacobian(x, v, idx, n_terrain) / w[:, None]

    lower = np.full(n_par, -np.inf)
    lower[:2] = 0.0
    upper = np.full(n_par, np.inf)
    best = None
    messages = []
    for x0 in _initial_guesses(v, p, idx, n_terrain, initial, labels):
        x0 = np.array(x0, dtype=float)
        x0[:2] = np.maximum(x0[:2], 0.0)
        try:
            sol = scipy.optimize.least_squares(
                fun,
                x0,
                jac=jac,
                bounds=(lower, upper),
                method="trf",
                x_scale="jac",
                xtol=1e-15,
                ftol=1e-15,
                gtol=1e-15,
                max_nfev=int(max_nfev),
            )
        except (ValueError, np.linalg.LinAlgError) as exc:
            messages.append(str(exc))
            continue
        messages.append(sol.message)
        if sol.status <= 0 or not np.all(np.isfinite(sol.x)):
            continue
        if best is None or sol.cost < best.cost:
            best = sol
    if best is None:
        raise IdentificationError(
            "parameter identification failed", "; ".join(dict.fromkeys(messages))
        )

    x = best.x
    J = jac(x)
    sv = np.linalg.svd(J, compute_uv=False)
    if sv[-1] <= sv[0] * 1e-10:
        raise IdentificationError(
            "parameters are not identifiable from these trials (singular Jacobian; each "
            "terrain needs trials at more than one speed and the speeds must separate Km and Kv)",
            best.message,
        )
    r_weighted = fun(x)
    dof = n - n_par
    names = ("Km", "Kv", *(f"Kt[{t}]" for t in labels))
    jtj_inv = np.linalg.inv(J.T @ J)
    if absolute_sigma:
        cov = jtj_inv
        quantile = float(scipy.stats.norm.ppf(0.5 + confidence / 2))
    elif dof > 0:
        cov = jtj_inv * float(r_weighted @ r_weighted) / dof
        quantile = float(scipy.stats.t.ppf(0.5 + confidence / 2, dof))
    else:
        cov = np.full((n_par, n_par), np.inf)
        quantile = math.inf
    se = np.sqrt(np.diag(cov))
    intervals = {}
    for k, name in enumerate(names):
        half = quantile * se[k]
        lo, hi = x[k] - half, x[k] + half
        if k < 2:
            lo = max(lo, 0.0)
        intervals[name] = (float(lo), float(hi))
    message = best.message
    active = [names[k] for k in range(2) if best.active_mask[k] != 0]
    if active:
        message += f" (at the bound 0: {', '.join(active)}; its interval is one-sided)"
    weak = [
        names[k]
        for k in range(n_par)
        if math.isfinite(se[k]) and se[k] > abs(x[k]) and abs(x[k]) > 0
    ]
    if weak:
        message += (
            f" (poorly determined, standard error larger than the value: {', '.join(weak)}; "
            "more distinct speeds per terrain would separate the parameters)"
        )
    if dof == 0 and not absolute_sigma:
        message += " (no residual degrees of freedom: intervals are unbounded)"
    residuals = _residual_parts(x, v, idx)[0] - p
    return IdentificationResult(
        Km=float(x[0]),
        Kv=float(x[1]),
        Kt={t: float(x[2 + k]) for k, t in enumerate(labels)},
        residuals_w=residuals,
        rmse_w=float(np.sqrt(np.mean(residuals**2))),
        confidence_intervals=intervals,
        covariance=cov,
        parameter_names=names,
        message=message,
        standard_errors={name: float(se[k]) for k, name in enumerate(names)},
        dof=dof,
        confidence=float(confidence),
    )
