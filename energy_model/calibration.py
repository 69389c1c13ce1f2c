"""Calibration of the extended vehicle model from trips with electrical monitoring.

Each 1 Hz sample gives speed ``v``, acceleration ``a``, grade ``theta`` and the measured
battery power ``P`` (positive = discharge). The parameters of
:func:`energy_model.power.battery_power` are fitted by non-linear least squares over all
samples (``scipy.optimize.least_squares``, bounded trust-region):

    min  sum_i (P_model(v_i, a_i, theta_i; p) - P_i)^2

Identifiability
---------------
The model sees the vehicle only through these combinations:

* ``Km`` (copper loss), ``Kv`` (aerodynamics / eta), ``Kt`` (rolling / eta) and
  ``auxiliary_power_w``: identifiable (``Kt`` from steady driving, ``Kv`` from its speed
  dependence, ``Km`` from the quadratic growth with force, i.e. from hard acceleration,
  ``auxiliary_power_w`` from standstill and the intercept).
* ``mass_kg`` and ``drivetrain_efficiency`` enter the grade and inertia forces only as
  ``mass/eta`` (times ``rotating_mass_factor`` for inertia): **only the ratio is
  identifiable**. ``mass_kg`` is therefore fixed (1919 kg for the MOTIVES car, from its
  dynamometer settings) and ``drivetrain_efficiency`` is the fitted ratio given that mass;
  any error in the assumed mass moves into the efficiency (an assumed mass above
  ``true mass / true eta`` drives it to its bound 1, which is then flagged).
* Bounds: efficiencies in (0, 1], ``Km``, ``Kv``, ``Kt`` and ``auxiliary_power_w`` >= 0 (a
  vehicle that returns more energy than it takes, or a negative load, is not a vehicle;
  without the bounds short noisy drives fitted ``regen_efficiency`` 1.3).
* ``rotating_mass_factor`` is confounded with ``drivetrain_efficiency`` through the inertia
  term and separable only by the (weak) grade term: fixed at 1 unless asked for; then the
  fitted efficiency absorbs the rotating inertia (it can exceed the true efficiency, up to
  its bound 1).
* The physical constants inside ``Kv`` and ``Kt`` (``rho*Cd*Af``, ``f_rl``) are not
  separable from ``eta``.
* ``regen_efficiency`` is identifiable from the braking samples (the ratio of recovered to
  modelled negative power); on a dynamometer with no grade it is well determined.

Confidence intervals are 95 % Student-t intervals from a cluster-robust covariance with one
cluster per trip or test. Samples within a trip are strongly autocorrelated, so the naive
``s^2 (J^T J)^-1`` would be far too narrow; clustering by trip treats trips as the
independent units. With ``A = J^T J``, ``A_c = J_c^T J_c`` and ``u_c = J_c^T r_c`` the
covariance is the CR3 (jackknife) form

    ``C = (G-1)/G * sum_c (A - A_c)^-1 u_c u_c^T (A - A_c)^-1``,

each trip's score taken with that trip left out (the leverage-corrected residual
``(I - H_cc)^-1 r_c`` through the Woodbury identity). The plain sandwich
``A^-1 (sum_c u_c u_c^T) A^-1 G/(G-1)`` is biased low with few trips per parameter. The
critical value is the t quantile with ``G - 1`` degrees of freedom (2.26 for 10 trips), not
the normal 1.96. Monte Carlo, 80 simulated calibrations of 8 and of 10 drives of 300 s
(exact speed, 200 W power noise): per-parameter coverage 0.93-0.99 (plain sandwich with t:
0.91-0.99; normal intervals: 0.75-0.90); tests/energy_model/test_calibration.py checks it.
With fewer clusters than parameters + 2 the naive covariance is used (t with ``n - k``
degrees of freedom) and flagged.

Speed from positions (errors in variables)
------------------------------------------
With ``speed_source="gnss"`` the regressors are estimates: the fit is exact only for exact
speed and acceleration (on-board speed, or a dynamometer). Two effects bias it:

* **Noise in the acceleration estimate.** It enters the drive force as ``k_r m e / eta``:
  least squares attenuates the inertia coefficient (``mass/eta`` looks smaller, the
  efficiency larger), and ``Km F^2`` and the regeneration split turn its variance into
  apparent load. With the default queue (``max(Q, 2)``) and 0.5 m noise at 1 Hz the
  acceleration std is 0.5 m/s^2, about the vehicle's own, and simulated drives fitted
  ``drivetrain_efficiency`` 1.23 and ``regen_efficiency`` 1.35 (true 0.9 and 0.7). The
  default for ``"gnss"`` therefore chooses the acceleration queue from a variance target,
  ``target_acceleration_variance = 0.1^2`` (m/s^2)^2 (:data:`GNSS_ACCELERATION_STD_MPS2`):
  at most ~2 % attenuation against drive-cycle accelerations of 0.5-1 m/s^2 std.
* **Smoothing by the queues.** The estimates are the motion averaged over the queue,
  the measured power is not: sharp changes of acceleration (pedal steps) are smeared into
  neighbouring samples and their losses misattributed. This bias does not vanish with
  more data. On simulated 1 Hz drive cycles with steps of acceleration up to 2.5 m/s^2 and
  0.5 m position noise (tests/energy_model/test_calibration.py; true ``Kt`` 436 N,
  auxiliary 400 W, ``regen_efficiency`` 0.7, ``drivetrain_efficiency`` 0.9) the fit gives
  ``Kt`` 467 N (+7 %), ``Kv`` within 1 %, ``drivetrain_efficiency`` 0.915, but
  ``regen_efficiency`` 0.87, ``Km`` +60 % and the auxiliary power about 100 W; those 95 %
  intervals (which describe sampling spread only) do not cover the truth. The former
  default (acceleration queue ``max(Q, 2)``) gave ``Kt`` 365 N, auxiliary 1143 W and the
  efficiency at its bound. The calibrated vehicle predicts the energy of new drives through
  the same GNSS pipeline within about 2 %.
  Treat GNSS-calibrated parameters as an energy model, not as physical constants.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import budget
from .io.motives import LabTest
from .power import battery_power
from .trace import Trace
from .vehicle import Vehicle

__all__ = [
    "CalibrationResult",
    "FITTABLE",
    "DEFAULT_FIT",
    "MOTIVES_MASS_KG",
    "GNSS_ACCELERATION_STD_MPS2",
    "calibrate",
    "calibration_samples",
]

MOTIVES_MASS_KG = 1919.0
# Target std of the acceleration estimate when calibrating from positions (module docstring).
GNSS_ACCELERATION_STD_MPS2 = 0.1
FITTABLE = (
    "Km",
    "Kv",
    "Kt",
    "drivetrain_efficiency",
    "regen_efficiency",
    "auxiliary_power_w",
    "rotating_mass_factor",
)
DEFAULT_FIT = (
    "Km",
    "Kv",
    "Kt",
    "drivetrain_efficiency",
    "regen_efficiency",
    "auxiliary_power_w",
)
_START = {
    "Km": 1e-4,
    "Kv": 0.4,
    "Kt": 200.0,
    "drivetrain_efficiency": 0.9,
    "regen_efficiency": 0.7,
    "auxiliary_power_w": 400.0,
    "rotating_mass_factor": 1.0,
}
_SCALE = {
    "Km": 1e-4,
    "Kv": 0.1,
    "Kt": 100.0,
    "drivetrain_efficiency": 0.1,
    "regen_efficiency": 0.1,
    "auxiliary_power_w": 100.0,
    "rotating_mass_factor": 0.1,
}
_BOUNDS = {
    "Km": (0.0, 0.05),
    "Kv": (0.0, 20.0),
    "Kt": (0.0, 1e5),
    "drivetrain_efficiency": (0.05, 1.0),
    "regen_efficiency": (0.0, 1.0),
    "auxiliary_power_w": (0.0, 1e5),
    "rotating_mass_factor": (0.5, 3.0),
}
_STRUCTURAL = {
    "mass_kg": "not identifiable: enters only as mass/drivetrain_efficiency; fixed",
    "drivetrain_efficiency": "identifiable only as mass/eta: the value holds for the fixed mass",
    "rotating_mass_factor": "confounded with drivetrain_efficiency through the inertia term",
    "Kv": "identifiable (battery-referred rho*Cd*Af/(2 eta); its factors are not separable)",
    "Kt": "identifiable (battery-referred f_rl*m*g/eta; its factors are not separable)",
    "Km": "identifiable from the growth of loss with force (hard acceleration)",
    "regen_efficiency": "identifiable from braking samples",
    "auxiliary_power_w": "identifiable from standstill and the intercept",
}


@dataclass(frozen=True)
class CalibrationResult:
    """A fitted vehicle with its uncertainty.

    Parameters
    ----------
    vehicle : Vehicle
        The calibrated vehicle (fixed values where not fitted; ``Kt`` under the calibration's
        terrain label), ready for the planner, trip energy and storage.
    parameters : dict of str to float
        Fitted values, in model units (``Km`` [W/N^2], ``Kv`` [N s^2/m^2], ``Kt`` [N],
        efficiencies [-], ``auxiliary_power_w`` [W]).
    std_errors : dict of str to float
        Cluster-robust standard errors, same units.
    ci95 : dict of str to (float, float)
        95 % confidence intervals, same units.
    fixed : dict of str to float
        Parameters held fixed (``mass_kg`` always).
    correlation : dict of str to dict of str to float
        Correlation matrix of the fitted parameters' estimates.
    identifiability : dict of str to str
        Per parameter: structural statement, plus ``weakly identified`` flags from the data
        (relative standard error above 50 %, or a correlation above 0.95 with another).
    residual_rms_w, residual_mean_w : float
        RMS and mean of ``P_model - P_measured`` over the samples [W].
    energy_rel_error : dict of str to float
        Per trip/test: ``E_model / E_measured - 1`` (in-sample) [-].
    n_samples, n_units : int
        Samples and trips/tests used.
    source : str
        ``lab``, ``road`` or ``both``.
    speed_source : str
        ``can`` (on-board speed) or ``gnss`` (positions, as at estimation time).
    ci_method : str
        ``cluster-robust`` or ``naive`` (too few clusters).
    options : dict
        Options the calibration ran with.
    gnss_speed_scale : float or None
        With ``speed_source="can"``: ``sum on-board distance / sum GNSS distance`` over the
        road trips with positions (None without any), the factor that maps GNSS speeds onto
        the speed scale the parameters refer to
        (:func:`energy_model.kinematics.rescale_kinematics`) [-].
    """

    vehicle: Vehicle
    parameters: dict
    std_errors: dict
    ci95: dict
    fixed: dict
    correlation: dict
    identifiability: dict
    residual_rms_w: float
    residual_mean_w: float
    energy_rel_error: dict
    n_samples: int
    n_units: int
    source: str
    speed_source: str
    ci_method: str
    options: dict = field(default_factory=dict)
    gnss_speed_scale: float | None = None

    def to_dict(self) -> dict:
        """JSON-ready summary."""
        return {
            "vehicle": self.vehicle.model_dump(),
            "parameters": dict(self.parameters),
            "std_errors": dict(self.std_errors),
            "ci95": {k: [lo, hi] for k, (lo, hi) in self.ci95.items()},
            "fixed": dict(self.fixed),
            "correlation": self.correlation,
            "identifiability": dict(self.identifiability),
            "residual_rms_w": self.residual_rms_w,
            "residual_mean_w": self.residual_mean_w,
            "energy_rel_error": dict(self.energy_rel_error),
            "n_samples": self.n_samples,
            "n_units": self.n_units,
            "source": self.source,
            "speed_source": self.speed_source,
            "ci_method": self.ci_method,
            "options": dict(self.options),
            "gnss_speed_scale": self.gnss_speed_scale,
        }


def calibration_samples(
    unit,
    *,
    speed_source: str = "can",
    grade_window_m: float = 100.0,
    gnss_options: dict | None = None,
):
    """Regressors and measured power of one trip or test.

    Parameters
    ----------
    unit : Trace or LabTest
        A road trip (needs channels ``power_w``, and ``speed_mps`` for ``speed_source="can"``)
        or a dynamometer test (flat, speed from the dynamometer).
    speed_source : str
        ``"can"``: on-board speed, acceleration by central differences, grade from elevation
        over the integrated distance. ``"gnss"``: :func:`energy_model.kinematics.gnss_kinematics`
        with ``gnss_options`` (without an ``acceleration_Q`` or
        ``target_acceleration_variance`` there, the target is
        ``GNSS_ACCELERATION_STD_MPS2**2``: see the module docstring on errors in variables).
        Lab tests always use the dynamometer speed.
    grade_window_m : float
        Elevation smoothing length [m].
    gnss_options : dict, optional
        Keyword arguments for ``gnss_kinematics``.

    Returns
    -------
    speed_mps, acceleration_mps2, slope_rad, power_w, step_s : numpy.ndarray
    """
    from .kinematics import can_kinematics, gnss_kinematics
    from .trip_energy import sample_intervals

    if isinstance(unit, LabTest):
        t = np.asarray(unit.time_s, dtype=float)
        v = np.asarray(unit.speed_mps, dtype=float)
        a = np.gradient(v, t) if v.size > 1 else np.zeros_like(v)
        return v, a, np.zeros_like(v), np.asarray(unit.power_w, dtype=float), sample_intervals(t)
    if not isinstance(unit, Trace):
        raise ValueError(
            f"calibration data must be Trace or LabTest objects, got {type(unit).__name__}"
        )
    label = unit.name or "<trace>"
    if "power_w" not in unit.channels:
        raise ValueError(f"trace {label!r} has no 'power_w' channel (battery power) to fit")
    if speed_source == "can":
        kin = can_kinematics(unit, grade_window_m=grade_window_m)
    elif speed_source == "gnss":
        opts = dict(gnss_options or {})
        opts.setdefault("grade_window_m", grade_window_m)
        if opts.get("acceleration_Q") is None and opts.get("target_acceleration_variance") is None:
            # errors in variables: bound the acceleration noise (module docstring)
            opts["target_acceleration_variance"] = GNSS_ACCELERATION_STD_MPS2**2
        kin = gnss_kinematics(unit, **opts)
    else:
        raise ValueError(f"speed_source must be 'can' or 'gnss', got {speed_source!r}")
    return (
        kin.speed_mps,
        kin.acceleration_mps2,
        kin.slope_rad,
        np.asarray(unit.channels["power_w"], dtype=float),
        sample_intervals(unit.time_s),
    )


def _gnss_speed_scale(units) -> float | None:
    """``sum on-board distance / sum GNSS distance`` over the road trips that have both."""
    from .kinematics import gnss_distance_m
    from .trip_energy import sample_intervals

    can = gnss = 0.0
    for unit in units:
        if isinstance(unit, Trace) and "speed_mps" in unit.channels:
            d = gnss_distance_m(unit)
            if d > 0:
                can += float(np.dot(unit.channels["speed_mps"], sample_intervals(unit.time_s)))
                gnss += d
    return can / gnss if gnss > 0 and can > 0 else None


def _unit_name(unit, i: int) -> str:
    name = getattr(unit, "name", "") or ""
    return name if name else f"#{i}"


def calibrate(
    data,
    *,
    mass_kg: float = MOTIVES_MASS_KG,
    fit=DEFAULT_FIT,
    fixed: dict | None = None,
    speed_source: str = "can",
    grade_window_m: float = 100.0,
    gnss_options: dict | None = None,
    cruise_speed_mps: float | None = 10.0,
    initial: dict | None = None,
    terrain: str = "road",
) -> CalibrationResult:
    """Fit the extended vehicle model to trips and/or dynamometer tests.

    Parameters
    ----------
    data : Trace, LabTest or iterable of them
        Road trips with ``power_w`` (and ``speed_mps`` for CAN speed), dynamometer tests, or
        a mix (``source`` then reads ``both``).
    mass_kg : float
        Vehicle mass, held fixed (not identifiable separately from the efficiency) [kg].
    fit : sequence of str
        Parameters to fit, from :data:`FITTABLE`.
    fixed : dict, optional
        Values for parameters not fitted (defaults: those of
        :class:`~energy_model.vehicle.Vehicle`, i.e. ``rotating_mass_factor`` 1,
        ``regen_efficiency`` 0 and ``auxiliary_power_w`` 0, and ``drivetrain_efficiency`` 1).
    speed_source : str
        ``"can"`` or ``"gnss"`` (see :func:`calibration_samples`).
    grade_window_m : float
        Elevation smoothing length [m].
    gnss_options : dict, optional
        Options of :func:`energy_model.kinematics.gnss_kinematics` for ``"gnss"``.
    cruise_speed_mps : float or None
        Planner cruise speed stored in the vehicle [m/s].
    initial : dict, optional
        Starting values for the fitted parameters.
    terrain : str
        Terrain label under which the fitted ``Kt`` is stored in the vehicle.

    Returns
    -------
    CalibrationResult
    """
    from scipy.optimize import least_squares

    if isinstance(data, (Trace, LabTest)):
        data = [data]
    units = list(data)
    if not units:
        raise ValueError("data is empty: give at least one trip or test")
    fit = tuple(fit)
    bad = [p for p in fit if p not in FITTABLE]
    if bad or not fit:
        raise ValueError(f"fit must name parameters from {FITTABLE}; got {list(fit)}")
    if len(set(fit)) != len(fit):
        raise ValueError(f"fit names a parameter twice: {list(fit)}")
    fixed = dict(fixed or {})
    clash = sorted(set(fixed) & set(fit))
    if clash:
        raise ValueError(f"parameters both fitted and fixed: {clash}")
    unknown = sorted(set(fixed) - set(FITTABLE) - {"mass_kg"})
    if unknown:
        raise ValueError(f"fixed names unknown parameter(s) {unknown}")
    mass_kg = float(fixed.pop("mass_kg", mass_kg))
    if not np.isfinite(mass_kg) or mass_kg <= 0:
        raise ValueError(f"mass_kg must be positive [kg], got {mass_kg!r}")
    # Values of parameters not fitted: the vehicle's own defaults, and eta = 1 (Kv and Kt are
    # battery-referred already; eta then only scales the grade and inertial forces).
    defaults = Vehicle.model_fields
    base = {
        "Km": 0.0,
        "Kv": 0.0,
        "Kt": 0.0,
        "drivetrain_efficiency": 1.0,
        "regen_efficiency": defaults["regen_efficiency"].default,
        "auxiliary_power_w": defaults["auxiliary_power_w"].default,
        "rotating_mass_factor": defaults["rotating_mass_factor"].default,
    }
    base.update({k: float(v) for k, v in fixed.items()})

    kinds = set()
    cols = []
    names = []
    for i, unit in enumerate(units):
        kinds.add("lab" if isinstance(unit, LabTest) else "road")
        cols.append(
            calibration_samples(
                unit,
                speed_source=speed_source,
                grade_window_m=grade_window_m,
                gnss_options=gnss_options,
            )
        )
        names.append(_unit_name(unit, i))
    v, a, th, P, dt = (np.concatenate(c) for c in zip(*cols, strict=True))
    cluster = np.concatenate([np.full(len(c[0]), j) for j, c in enumerate(cols)])
    if v.size < len(fit) + 2:
        raise ValueError(f"only {v.size} samples for {len(fit)} parameters")

    def vehicle_of(x) -> Vehicle:
        vals = dict(base)
        vals.update(dict(zip(fit, (float(xi) for xi in x), strict=True)))
        vals["Kt"] = {terrain: vals["Kt"]}
        return Vehicle(mass_kg=mass_kg, cruise_speed_mps=cruise_speed_mps, **vals)

    def residual(x):
        budget.check()  # a caller's time budget (energy_model.budget.within) stops the fit
        return battery_power(vehicle_of(x), v, a, th) - P

    start = dict(_START)
    start.update(initial or {})
    x0 = np.array([start[p] for p in fit], dtype=float)
    lo = np.array([_BOUNDS[p][0] for p in fit])
    hi = np.array([_BOUNDS[p][1] for p in fit])
    x0 = np.clip(x0, lo + 1e-12 * (hi - lo), hi - 1e-12 * (hi - lo))
    sol = least_squares(residual, x0, bounds=(lo, hi), x_scale=np.array([_SCALE[p] for p in fit]))
    if not sol.success:
        raise ValueError(f"calibration did not converge: {sol.message}")
    x = sol.x
    r = sol.fun
    J = sol.jac
    # Cluster-robust covariance (module docstring).
    G = len(units)
    k = len(fit)
    try:
        bread = np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        bread = np.linalg.pinv(J.T @ J)
    if G >= k + 2:
        # CR3 (jackknife) cluster-robust covariance: the score of cluster g is taken with
        # that cluster left out of the fit, (A - A_g)^-1 u_g with A = J^T J, A_g = J_g^T J_g
        # and u_g = J_g^T r_g (the leverage-corrected residual (I - H_gg)^-1 r_g through the
        # Woodbury identity), and C = (G-1)/G sum_g (A - A_g)^-1 u_g u_g^T (A - A_g)^-1.
        A = J.T @ J
        cov = np.zeros((k, k))
        for j in range(G):
            sel = cluster == j
            Jg = J[sel]
            try:
                step = np.linalg.solve(A - Jg.T @ Jg, Jg.T @ r[sel])
            except np.linalg.LinAlgError:
                step = np.linalg.pinv(A - Jg.T @ Jg) @ (Jg.T @ r[sel])
            cov += np.outer(step, step)
        cov *= (G - 1.0) / G
        ci_method = "cluster-robust"
    else:
        cov = bread * float(r @ r) / max(1, r.size - k)
        ci_method = "naive"
    from scipy.stats import t as student

    dof = G - 1 if ci_method == "cluster-robust" else max(1, r.size - k)
    crit = float(student.ppf(0.975, dof))
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se, se)
    corr = np.where(np.isfinite(corr), corr, 0.0)

    vehicle = vehicle_of(x)
    params = {p: float(xi) for p, xi in zip(fit, x, strict=True)}
    std_errors = {p: float(s) for p, s in zip(fit, se, strict=True)}
    ci95 = {
        p: (float(xi - crit * s), float(xi + crit * s)) for p, xi, s in zip(fit, x, se, strict=True)
    }
    ident = {}
    for i, p in enumerate(fit):
        notes = [_STRUCTURAL.get(p, "")]
        rel = se[i] / abs(x[i]) if x[i] != 0 else np.inf
        if rel > 0.5:
            notes.append(f"weakly identified by these data (relative std error {rel:.0%})")
        for j, q in enumerate(fit):
            if j != i and abs(corr[i, j]) > 0.95:
                notes.append(f"estimate correlated with {q} (r = {corr[i, j]:+.2f})")
        if abs(x[i] - lo[i]) < 1e-9 * max(1.0, abs(lo[i])) or abs(x[i] - hi[i]) < 1e-9 * max(
            1.0, abs(hi[i])
        ):
            notes.append("at its bound: the interval is not meaningful")
        ident[p] = "; ".join(n for n in notes if n)
    ident["mass_kg"] = _STRUCTURAL["mass_kg"]
    fixed_out = {"mass_kg": mass_kg}
    fixed_out.update({p: base[p] for p in FITTABLE if p not in fit})
    model_p = r + P
    energy_rel = {}
    for j, name in enumerate(names):
        sel = cluster == j
        e_meas = float(np.dot(P[sel], dt[sel]))
        e_mod = float(np.dot(model_p[sel], dt[sel]))
        energy_rel[name] = e_mod / e_meas - 1.0 if e_meas != 0 else float("nan")
    source = "both" if len(kinds) == 2 else next(iter(kinds))
    return CalibrationResult(
        gnss_speed_scale=_gnss_speed_scale(units) if speed_source == "can" else None,
        vehicle=vehicle,
        parameters=params,
        std_errors=std_errors,
        ci95=ci95,
        fixed=fixed_out,
        correlation={
            p: {q: float(corr[i, j]) for j, q in enumerate(fit)} for i, p in enumerate(fit)
        },
        identifiability=ident,
        residual_rms_w=float(np.sqrt(np.mean(r * r))),
        residual_mean_w=float(np.mean(r)),
        energy_rel_error=energy_rel,
        n_samples=int(v.size),
        n_units=G,
        source=source,
        speed_source=speed_source,
        ci_method=ci_method,
        options={"grade_window_m": float(grade_window_m), **dict(gnss_options or {})},
    )
