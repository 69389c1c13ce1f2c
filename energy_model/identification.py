"""Identification of the tractive-model parameters from per-trial means (thesis Ch. 4-5).

Shared ``Km`` and ``Kv`` and one ``Kt`` per terrain are fitted by non-linear least squares
(``scipy.optimize.least_squares``, bounds ``Km, Kv >= 0``) to the (mean speed, mean power) of
each trial, Eq. 3.2 (thesis chapter 4)::

    r_i = (P(v_i; Km, Kv, Kt[terrain_i]) - p_i) / w_i

with ``w_i = 1`` or the given standard deviation of ``p_i``. Confidence intervals are Wald
intervals from the Jacobian at the optimum, ``cov = s^2 (J^T J)^{-1}`` with the residual
variance ``s^2 = sum(r^2) / (n - p)`` (or ``s^2 = 1`` with ``absolute_sigma``), and Student's
t quantile with ``n - p`` degrees of freedom.

With few distinct speeds per terrain (two, as in the thesis's chapter 5) ``Km`` is often not
identifiable: the cost falls by hundredths of a watt along a ridge ``Km`` -> large, ``Kv``,
``Kt`` -> small, and the optimiser runs out of evaluations. :func:`fit_at_fixed_km` is the
profile fit (``Kv`` and ``Kt`` per terrain at a given ``Km``), and
:func:`identify_with_fallback` the full fit that falls back on it: the plain fit; on failure
the full fit restarted from the profile fit at a fallback ``Km``; if that fails too, the
profile fit itself, with ``Km`` fixed (interval ``[Km, Km]``) and a note saying so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import budget
from .tractive import TractiveModel

__all__ = [
    "FallbackIdentification",
    "IdentificationError",
    "IdentificationResult",
    "fit_at_fixed_km",
    "identify_parameters",
    "identify_with_fallback",
]


class IdentificationError(ValueError):
    """The parameter fit failed.

    Attributes
    ----------
    optimizer_message : str
        What the optimiser said.
    reason : str
        ``"optimizer"`` (no start converged) or ``"singular"`` (the Jacobian at the optimum
        is singular: the trials cannot separate the parameters, at any fixed ``Km`` either).
    """

    def __init__(
        self, message: str, optimizer_message: str = "", *, reason: str = "optimizer"
    ) -> None:
        super().__init__(message if not optimizer_message else f"{message}: {optimizer_message}")
        self.optimizer_message = optimizer_message
        self.reason = reason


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
    fixed : dict of str to float
        Parameters held fixed rather than fitted (``{"Km": value}`` from
        :func:`fit_at_fixed_km`; empty from :func:`identify_parameters`); their interval is
        ``[value, value]`` and their standard error 0 [parameter units].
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
    fixed: dict = field(default_factory=dict)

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


def _trials(mean_speed_mps, mean_power_w, terrain, *, shared):
    """Checked per-trial arrays: speeds [m/s], powers [W], terrain labels, terrain index."""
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
    n_par = len(shared) + len(labels)
    if n < n_par:
        names = ", ".join(shared) + " and Kt"
        fixed = "" if "Km" in shared else "; Km fixed"
        raise ValueError(
            f"mean_speed_mps: {n} trials are fewer than the {n_par} parameters "
            f"({names} for {len(labels)} terrains{fixed})"
        )
    return v, p, labels, idx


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


def _check_fit_options(max_nfev, confidence) -> None:
    if isinstance(max_nfev, bool) or not isinstance(max_nfev, (int, np.integer)) or max_nfev < 1:
        raise ValueError(f"max_nfev must be a positive integer, got {max_nfev!r}")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")


def _least_squares(fun, jac, x0, lower, max_nfev):
    """Trust-region reflective least squares from ``x0``, bounded below by ``lower``."""
    import scipy.optimize

    return scipy.optimize.least_squares(
        fun,
        x0,
        jac=jac,
        bounds=(lower, np.full(len(x0), np.inf)),
        method="trf",
        x_scale="jac",
        xtol=1e-15,
        ftol=1e-15,
        gtol=1e-15,
        max_nfev=int(max_nfev),
    )


def _wald(J, r, dof, confidence, absolute_sigma=False):
    """Covariance of the fitted parameters and the quantile of their Wald intervals.

    ``cov = (J^T J)^{-1}`` with a normal quantile when the weights are absolute, else
    ``cov = s^2 (J^T J)^{-1}``, ``s^2 = r^T r / dof``, with Student's t quantile at ``dof``
    degrees of freedom; without degrees of freedom both are infinite.
    """
    import scipy.stats

    if absolute_sigma:
        return np.linalg.inv(J.T @ J), float(scipy.stats.norm.ppf(0.5 + confidence / 2))
    if dof > 0:
        cov = np.linalg.inv(J.T @ J) * float(r @ r) / dof
        return cov, float(scipy.stats.t.ppf(0.5 + confidence / 2, dof))
    n = J.shape[1]
    return np.full((n, n), np.inf), math.inf


def _result(x, cov, quantile, labels, residuals, message, dof, confidence, fixed=None):
    """The :class:`IdentificationResult` of parameters ``x = (Km, Kv, Kt...)``: intervals
    ``x -/+ quantile * se`` (``Km`` and ``Kv`` cut at 0), a point for a fixed parameter."""
    fixed = fixed or {}
    names = ("Km", "Kv", *(f"Kt[{t}]" for t in labels))
    se = np.sqrt(np.diag(cov))
    intervals = {}
    for k, name in enumerate(names):
        if name in fixed:
            intervals[name] = (fixed[name], fixed[name])
            continue
        half = quantile * se[k]
        lo, hi = x[k] - half, x[k] + half
        if k < 2:
            lo = max(lo, 0.0)
        intervals[name] = (float(lo), float(hi))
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
        fixed=dict(fixed),
    )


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
    v, p, labels, idx = _trials(mean_speed_mps, mean_power_w, terrain, shared=("Km", "Kv"))
    n = v.shape[0]
    n_terrain = len(labels)
    n_par = 2 + n_terrain
    if power_std_w is None:
        w = np.ones(n)
    else:
        w = _vector("power_std_w", power_std_w)
        if w.shape[0] != n:
            raise ValueError(f"power_std_w has {w.shape[0]} values but there are {n} trials")
        if np.any(w <= 0):
            raise ValueError("power_std_w must be positive")
    _check_fit_options(max_nfev, confidence)

    def fun(x):
        budget.check()  # a caller's time budget (energy_model.budget.within) stops the fit
        return (_residual_parts(x, v, idx)[0] - p) / w

    def jac(x):
        return _jacobian(x, v, idx, n_terrain) / w[:, None]

    lower = np.full(n_par, -np.inf)
    lower[:2] = 0.0
    best = None
    messages = []
    for x0 in _initial_guesses(v, p, idx, n_terrain, initial, labels):
        x0 = np.array(x0, dtype=float)
        x0[:2] = np.maximum(x0[:2], 0.0)
        try:
            sol = _least_squares(fun, jac, x0, lower, max_nfev)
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
            reason="singular",
        )
    dof = n - n_par
    cov, quantile = _wald(J, fun(x), dof, confidence, absolute_sigma)
    names = ("Km", "Kv", *(f"Kt[{t}]" for t in labels))
    se = np.sqrt(np.diag(cov))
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
    return _result(x, cov, quantile, labels, residuals, message, dof, confidence)


def fit_at_fixed_km(
    mean_speed_mps,
    mean_power_w,
    terrain,
    km,
    *,
    confidence: float = 0.95,
    max_nfev: int = 2000,
) -> IdentificationResult:
    """Fit ``Kv`` and a ``Kt`` per terrain to per-trial means at a fixed ``Km`` (Eq. 3.2).

    The profile of :func:`identify_parameters` along ``Km``: the same residuals
    ``P(v_i; Km, Kv, Kt[terrain_i]) - p_i`` with ``Km`` held at ``km``, bounds ``Kv >= 0``,
    Wald intervals from the Jacobian of the fitted parameters (``cov = s^2 (J^T J)^{-1}``,
    ``s^2 = sum(r^2) / (n - p)`` with ``p = 1 +`` terrains, Student's t quantile). The start
    is exact for noise-free trials: each trial's force ``F`` from ``Km F^2 + v F = p``, then
    ``F = Kv v^2 + Kt`` by linear least squares.

    Parameters
    ----------
    mean_speed_mps : array_like
        Mean speed of each trial, shape ``(n,)``, non-negative [m/s].
    mean_power_w : array_like
        Mean electrical power of each trial, shape ``(n,)`` [W].
    terrain : sequence of str
        Terrain label of each trial, length ``n``.
    km : float
        The fixed copper-loss coefficient, finite, non-negative [W/N^2].
    confidence : float
        Coverage of the confidence intervals, in (0, 1) [-].
    max_nfev : int
        Largest number of residual evaluations of the optimiser [-].

    Returns
    -------
    IdentificationResult
        ``Km`` equal to ``km`` with interval ``[km, km]``, standard error 0, a zero row and
        column in ``covariance``, and ``fixed == {"Km": km}``; ``dof`` counts only the fitted
        parameters.

    Raises
    ------
    ValueError
        For a bad ``km`` or bad trials (as :func:`identify_parameters`; here at least
        ``1 +`` terrains trials).
    IdentificationError
        If the optimiser fails or ``Kv`` and the ``Kt`` cannot be separated (one speed per
        terrain: singular Jacobian).
    """
    try:
        km = float(km)
    except (TypeError, ValueError):
        raise ValueError(f"km must be a number [W/N^2], got {km!r}") from None
    if not math.isfinite(km) or km < 0:
        raise ValueError(f"km must be finite and non-negative [W/N^2], got {km!r}")
    v, p, labels, idx = _trials(mean_speed_mps, mean_power_w, terrain, shared=("Kv",))
    _check_fit_options(max_nfev, confidence)
    n = v.shape[0]
    n_terrain = len(labels)
    n_fit = 1 + n_terrain

    def full(y):
        return np.concatenate([[km], y])

    def fun(y):
        budget.check()
        return _residual_parts(full(y), v, idx)[0] - p

    def jac(y):
        return _jacobian(full(y), v, idx, n_terrain)[:, 1:]

    # start: the force of each trial from Km F^2 + v F - p = 0 (the root that is F = p / v
    # at Km = 0), then F = Kv v^2 + Kt by linear least squares
    with np.errstate(divide="ignore", invalid="ignore"):
        root = np.sqrt(np.maximum(v * v + 4.0 * km * p, 0.0))
        force = np.where(v + root > 0, 2.0 * p / (v + root), 0.0)
    M = np.zeros((n, n_fit))
    M[:, 0] = v * v
    M[np.arange(n), 1 + idx] = 1.0
    y0, *_ = np.linalg.lstsq(M, force, rcond=None)
    y0[0] = max(float(y0[0]), 0.0)
    lower = np.full(n_fit, -np.inf)
    lower[0] = 0.0
    try:
        sol = _least_squares(fun, jac, y0, lower, max_nfev)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise IdentificationError(f"fit at fixed Km = {km:.6g} W/N^2 failed", str(exc)) from None
    if sol.status <= 0 or not np.all(np.isfinite(sol.x)):
        raise IdentificationError(f"fit at fixed Km = {km:.6g} W/N^2 failed", sol.message)
    y = sol.x
    J = jac(y)
    sv = np.linalg.svd(J, compute_uv=False)
    if sv[-1] <= sv[0] * 1e-10:
        raise IdentificationError(
            f"Kv and Kt are not identifiable from these trials at fixed Km = {km:.6g} W/N^2 "
            "(singular Jacobian; each terrain needs trials at more than one speed)",
            sol.message,
            reason="singular",
        )
    r = fun(y)
    dof = n - n_fit
    cov_fit, quantile = _wald(J, r, dof, confidence)
    cov = np.zeros((n_fit + 1, n_fit + 1))
    cov[1:, 1:] = cov_fit
    message = sol.message
    if sol.active_mask[0] != 0:
        message += " (at the bound 0: Kv; its interval is one-sided)"
    message += f" (Km fixed at {km:.6g} W/N^2, not fitted)"
    if dof == 0:
        message += " (no residual degrees of freedom: intervals are unbounded)"
    return _result(full(y), cov, quantile, labels, r, message, dof, confidence, {"Km": km})


@dataclass(frozen=True)
class FallbackIdentification:
    """Result of :func:`identify_with_fallback`.

    Parameters
    ----------
    fit : IdentificationResult
        The parameters kept (``fit.fixed == {"Km": ..}`` when ``Km`` was fixed).
    stage : str
        What gave them: ``"fitted"`` (the plain fit of :func:`identify_parameters`),
        ``"restarted"`` (the full fit started from the fit at the fallback ``Km``, after the
        default starts failed) or ``"fixed_km"`` (both failed: :func:`fit_at_fixed_km` at
        the fallback ``Km``).
    note : str or None
        What was done and why, in words; None for ``"fitted"``.
    """

    fit: IdentificationResult
    stage: str
    note: str | None = None

    @property
    def km_fixed(self) -> bool:
        """Whether ``Km`` was held fixed rather than fitted."""
        return "Km" in self.fit.fixed


def identify_with_fallback(
    mean_speed_mps,
    mean_power_w,
    terrain,
    *,
    km_fallback=None,
    km_fallback_source: str | None = None,
    confidence: float = 0.95,
    max_nfev: int = 2000,
) -> FallbackIdentification:
    """Fit ``Km``, ``Kv`` and a ``Kt`` per terrain (Eq. 3.2), falling back on a fixed ``Km``.

    1. :func:`identify_parameters` from its default starts; if it succeeds, that fit
       (``stage="fitted"``, no note).
    2. Otherwise, with ``km_fallback``: :func:`fit_at_fixed_km` at ``km_fallback``, and
       :func:`identify_parameters` again from it (``stage="restarted"``).
    3. If that fails too, the fit at ``km_fallback`` itself (``stage="fixed_km"``: interval
       of ``Km`` ``[Km, Km]``, ``fit.fixed == {"Km": km_fallback}``); the note compares its
       RMSE with the fit at ``10 km_fallback`` to show the ridge along ``Km``.

    There is no default ``km_fallback``: ``Km`` ranges over orders of magnitude between
    vehicles (about 0.85 W/N^2 for the thesis's robot, 3e-5 W/N^2 for a car), so a value that
    the trials cannot give must come from the caller (the thesis's Table 5.1 fit in the
    chapter-5 reproduction, a known motor, a similar vehicle).

    Parameters
    ----------
    mean_speed_mps : array_like
        Mean speed of each trial, shape ``(n,)``, non-negative [m/s].
    mean_power_w : array_like
        Mean electrical power of each trial, shape ``(n,)`` [W].
    terrain : sequence of str
        Terrain label of each trial, length ``n``.
    km_fallback : float, optional
        Copper-loss coefficient to fall back on, finite, non-negative [W/N^2]. Without it,
        a failed plain fit raises its :class:`IdentificationError`.
    km_fallback_source : str, optional
        Where ``km_fallback`` comes from, quoted in the note (``"fit of Table 5.1"``).
    confidence : float
        Coverage of the confidence intervals, in (0, 1) [-].
    max_nfev : int
        Largest number of residual evaluations per start of the optimiser [-].

    Returns
    -------
    FallbackIdentification

    Raises
    ------
    ValueError
        For bad trials or a bad ``km_fallback``.
    IdentificationError
        The plain fit failed and no ``km_fallback`` was given, or the fit at
        ``km_fallback`` failed as well (e.g. one speed per terrain, ``reason="singular"``).
    """
    if km_fallback is not None:
        try:
            km = float(km_fallback)
        except (TypeError, ValueError):
            raise ValueError(f"km_fallback must be a number [W/N^2], got {km_fallback!r}") from None
        if not math.isfinite(km) or km < 0:
            raise ValueError(f"km_fallback must be finite and non-negative [W/N^2], got {km!r}")
    options = {"confidence": confidence, "max_nfev": max_nfev}
    try:
        fit = identify_parameters(mean_speed_mps, mean_power_w, terrain, **options)
    except IdentificationError as exc:
        if km_fallback is None:
            raise
        first = exc
    else:
        return FallbackIdentification(fit=fit, stage="fitted", note=None)
    source = f" ({km_fallback_source})" if km_fallback_source else ""
    try:
        profile = fit_at_fixed_km(mean_speed_mps, mean_power_w, terrain, km, **options)
    except IdentificationError as exc:
        raise IdentificationError(
            f"{first}; the fit at the fallback Km = {km:.6g} W/N^2{source} failed as well",
            exc.optimizer_message or str(exc),
            reason=exc.reason,
        ) from exc
    start = {"Km": profile.Km, "Kv": profile.Kv, "Kt": dict(profile.Kt)}
    try:
        fit = identify_parameters(mean_speed_mps, mean_power_w, terrain, initial=start, **options)
    except IdentificationError as exc:
        second = exc.optimizer_message or str(exc)
    else:
        note = (
            f"Km, Kv, Kt per terrain fitted, started from the fit at Km = {km:.6g} W/N^2"
            f"{source} after the default starts failed: {first}"
        )
        return FallbackIdentification(fit=fit, stage="restarted", note=note)
    far = None
    if km > 0:
        try:
            far = fit_at_fixed_km(mean_speed_mps, mean_power_w, terrain, 10.0 * km, **options)
        except IdentificationError:
            far = None
    rmse = f"profile RMSE {profile.rmse_w:.4f} W at Km = {km:.6g}"
    if far is not None:
        rmse += f", {far.rmse_w:.4f} W at Km = {10.0 * km:.6g}"
    if far is not None and far.rmse_w < profile.rmse_w:
        why = (
            f"the cost falls along Km ({rmse} W/N^2), so Km is not identifiable from these "
            "trials (too few distinct speeds per terrain)"
        )
    else:
        why = f"Km could not be fitted from these trials ({rmse} W/N^2)"
    note = (
        f"full fit failed ({first}; from the profile fit as well: {second}): {why}; Km fixed "
        f"at {km:.6g} W/N^2{source}, Kv and Kt per terrain fitted"
    )
    return FallbackIdentification(fit=profile, stage="fixed_km", note=note)
