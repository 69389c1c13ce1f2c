"""How far can the trip-energy accuracy on the MOTIVES road trips go? Model variants, scored.

:func:`energy_model.studies.validation.validate_motives` scores the delivered pipeline. This module
asks the follow-up question with the same folds: would a richer battery model or another
calibration objective do better? Every variant is calibrated on the training folds only and
scored on the held-out fold (Eq. 5.1 per trip), for CAN speed and for GNSS kinematics. An
*in-sample* fit (calibrated on all trips and scored on the same trips, with the trip-energy
error itself as the objective) shows what the same kinematics and model could reach if
nothing were held out: optimistic for that setting, not an estimate of accuracy, and not a
bound for other pipelines (other kinematics settings, or the speed scale of
:func:`~energy_model.studies.validation.validate_motives`, do better).

Variants
--------
All share ``F = Kv v^2 + Kt cos(theta) + (m g sin(theta) + m a) / eta``, ``P = Km F^2 + F v``
(:func:`energy_model.power.electrical_power`, ``m`` fixed at 1919 kg) and add the
auxiliary load ``P_aux``:

* ``baseline``: ``P_bat = P`` (``P >= 0``) or ``eta_r P`` (``P < 0``); least squares on the
  1 Hz power samples. The delivered model (:func:`energy_model.calibration.calibrate`).
* ``regen_fade``: regeneration fades below a speed ``v0`` (fitted):
  ``eta_r min(1, v / v0) P``. Motor braking torque falls at low speed; friction brakes
  take over.
* ``regen_cap``: the recovered power saturates at ``P_cap`` (fitted):
  ``-P_cap tanh(-eta_r P / P_cap)``. Battery charge-power limits and blended braking.
* ``aux_moving``: a second auxiliary term that applies only while moving (``v > 0.3 m/s``):
  cooling of the drive unit, power steering.
* ``energy_objective``: the baseline model, calibrated by least squares on the per-trip
  relative energy errors ``E_model / E_measured - 1`` (the quantity scored), not on the power
  samples.
* ``energy_objective_robust``: the same with a soft-L1 loss (``f_scale = 0.01``), which
  approximates the median.
* ``ambient_hvac`` (**not GNSS-only**: reads the trip's ambient temperature channel
  ``temp_c``): ``P_aux = a0 + a_h max(0, 16 degC - T) + a_c max(0, T - 24 degC)``, heating
  and cooling loads. The thresholds are fixed a priori (comfort band), not fitted.

Findings on the 104 trips (``evplan validate motives --model-study --json``, seed 0):

* cross-validated median accuracy, CAN speed: 96.74-97.15 % over the variants (baseline
  96.91); GNSS (the fixed setting of :func:`run_model_study`, vehicle calibrated on the GNSS
  kinematics themselves): 96.18-96.86 % (baseline 96.82, but worst 84.84 %). The delivered
  pipeline (vehicle calibrated on CAN speed, GNSS speeds mapped onto its speed scale,
  :func:`energy_model.studies.validation.validate_motives`) reaches 97.11 % and 87.21 %; without
  the speed scale, 96.23 % and 87.29 %. No model variant moves the median by more than its
  fold-to-fold noise (about 0.3-0.5 points);
* in-sample fit (calibrated on the scored trips, trip-energy objective): CAN speed 97.29 %
  (squared loss) and 97.40 % (soft-L1); GNSS with this module's fixed setting 96.81 % and
  96.75 %;
* the baseline's per-trip residual with CAN speed is a mean power offset with a standard
  deviation of 239 W over trips (10-90 %: -227 to +269 W), not explained by speed,
  acceleration, grade or, beyond a little, temperature: cabin climate, passengers, wind.
"""

from __future__ import annotations

import numpy as np

from ..tractive import GRAVITY_MPS2

__all__ = ["VARIANTS", "run_model_study", "variant_power"]

MASS_KG = 1919.0
MOVING_SPEED_MPS = 0.3
HEATING_BELOW_C = 16.0
COOLING_ABOVE_C = 24.0
VARIANTS = (
    "baseline",
    "regen_fade",
    "regen_cap",
    "aux_moving",
    "energy_objective",
    "energy_objective_robust",
    "ambient_hvac",
)
# Base parameters (Km, Kv, Kt, eta, eta_r, P_aux): start, scale, bounds.
_BASE_START = np.array([1e-4, 0.4, 200.0, 0.9, 0.7, 400.0])
_BASE_SCALE = np.array([1e-4, 0.1, 100.0, 0.1, 0.1, 100.0])
_BASE_LO = np.array([0.0, 0.0, 0.0, 0.05, 0.0, 0.0])
_BASE_HI = np.array([0.05, 20.0, 1e5, 1.0, 1.0, 1e5])
# Extra parameters per variant: (start, scale, low, high).
_EXTRA = {
    "regen_fade": [(3.0, 1.0, 0.01, 30.0)],  # v0 [m/s]
    "regen_cap": [(3e4, 1e4, 1e2, 1e6)],  # P_cap [W]
    "aux_moving": [(0.0, 100.0, -1e4, 1e4)],  # extra load while moving [W]
    "ambient_hvac": [(0.0, 10.0, 0.0, 1e3), (0.0, 10.0, 0.0, 1e3)],  # a_h, a_c [W/K]
}


def variant_power(variant: str, params, speed, acceleration, slope_rad, temp_c=None):
    """Battery power of a model variant (module docstring) [W], positive = discharge.

    Parameters
    ----------
    variant : str
        One of :data:`VARIANTS` (the two ``energy_objective`` variants use the baseline
        model).
    params : array_like
        ``(Km [W/N^2], Kv [N s^2/m^2], Kt [N], eta [-], eta_r [-], P_aux [W], *extra)`` with
        the extra parameters of the variant (``v0`` [m/s]; ``P_cap`` [W]; moving load [W];
        ``a_h``, ``a_c`` [W/K]).
    speed, acceleration, slope_rad : array_like
        Speed [m/s], acceleration [m/s^2], grade angle [rad].
    temp_c : array_like, optional
        Ambient temperature [degC] (``ambient_hvac`` only).
    """
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {', '.join(VARIANTS)}; got {variant!r}")
    p = np.asarray(params, dtype=float)
    Km, Kv, Kt, eta, eta_r, aux = p[:6]
    v = np.asarray(speed, dtype=float)
    th = np.asarray(slope_rad, dtype=float)
    f = (
        Kv * v * v
        + Kt * np.cos(th)
        + (MASS_KG * GRAVITY_MPS2 * np.sin(th) + MASS_KG * acceleration) / eta
    )
    P = Km * f * f + f * v
    if variant == "regen_fade":
        share = np.clip(v / p[6], 0.0, 1.0)
        out = np.where(P < 0, eta_r * share * P, P)
    elif variant == "regen_cap":
        cap = p[6]
        out = np.where(P < 0, -cap * np.tanh(-eta_r * P / cap), P)
    else:
        out = np.where(P < 0, eta_r * P, P)
    out = out + aux
    if variant == "aux_moving":
        out = out + p[6] * (v > MOVING_SPEED_MPS)
    elif variant == "ambient_hvac":
        if temp_c is None:
            raise ValueError("variant 'ambient_hvac' needs temp_c (ambient temperature [degC])")
        T = np.asarray(temp_c, dtype=float)
        out = (
            out
            + p[6] * np.maximum(0.0, HEATING_BELOW_C - T)
            + p[7] * np.maximum(0.0, T - COOLING_ABOVE_C)
        )
    return out


def _samples(kin, trace) -> dict:
    from ..trip_energy import sample_intervals

    return {
        "v": np.asarray(kin.speed_mps, dtype=float),
        "a": np.asarray(kin.acceleration_mps2, dtype=float),
        "th": np.asarray(kin.slope_rad, dtype=float),
        "T": np.asarray(trace.channels.get("temp_c", np.full(len(trace), np.nan)), dtype=float),
        "P": np.asarray(trace.channels["power_w"], dtype=float),
        "dt": sample_intervals(trace.time_s),
    }


def _energy(variant, p, s) -> float:
    return float(np.dot(variant_power(variant, p, s["v"], s["a"], s["th"], s["T"]), s["dt"]))


def _fit(variant: str, units: list[dict], truth: np.ndarray) -> np.ndarray:
    from scipy.optimize import least_squares

    model = "baseline" if variant.startswith("energy_objective") else variant
    extra = _EXTRA.get(model, [])
    x0 = np.r_[_BASE_START, [e[0] for e in extra]]
    sc = np.r_[_BASE_SCALE, [e[1] for e in extra]]
    lo = np.r_[_BASE_LO, [e[2] for e in extra]]
    hi = np.r_[_BASE_HI, [e[3] for e in extra]]
    if variant.startswith("energy_objective"):
        if len(units) < 2 * x0.size:
            raise ValueError(
                f"variant {variant!r} fits {x0.size} parameters to per-trip energies: it needs "
                f"at least {2 * x0.size} training trips, got {len(units)}"
            )

        def residual(x):
            p = x * sc
            return np.array([_energy(model, p, s) for s in units]) / truth - 1.0

        loss, f_scale = ("soft_l1", 0.01) if variant.endswith("robust") else ("linear", 1.0)
    else:
        cat = {k: np.concatenate([s[k] for s in units]) for k in units[0]}
        w = np.sqrt(cat["dt"])

        def residual(x):
            p = x * sc
            return (variant_power(model, p, cat["v"], cat["a"], cat["th"], cat["T"]) - cat["P"]) * w

        loss, f_scale = "linear", 1.0
    sol = least_squares(residual, x0 / sc, bounds=(lo / sc, hi / sc), loss=loss, f_scale=f_scale)
    if not sol.success:
        raise ValueError(f"variant {variant!r}: the fit did not converge: {sol.message}")
    return sol.x * sc


def _summary(acc) -> dict:
    acc = np.asarray(acc, dtype=float)
    return {
        "median_accuracy_pct": float(np.median(acc)),
        "mean_accuracy_pct": float(np.mean(acc)),
        "worst_accuracy_pct": float(np.min(acc)),
    }


def run_model_study(
    data_dir,
    *,
    folds: int = 5,
    seed: int = 0,
    trip_ids=None,
    variants=VARIANTS,
    gnss_setting=None,
    progress=None,
) -> dict:
    """Cross-validate the model variants of the module docstring on the MOTIVES road trips.

    Parameters
    ----------
    data_dir : str or os.PathLike
        The ``motives`` folder.
    folds, seed : int
        Folds and shuffle seed, the same assignment as
        :func:`energy_model.studies.validation.validate_motives` [-].
    trip_ids : sequence of str, optional
        Subset of trips (default all).
    variants : sequence of str
        From :data:`VARIANTS`.
    gnss_setting : dict, optional
        Keyword arguments of :func:`energy_model.kinematics.gnss_kinematics` for the GNSS
        kinematics. Default: automatic Q, the speed-banded acceleration queue
        ``((8, 4), (18, 7), (inf, 10))``, the data set's 0.13 s lag and no glitch filter,
        which is what the training folds of ``validate_motives`` chose in 4 of 5 folds
        (seed 0); one fixed setting here, so the comparison is between models only.
    progress : callable, optional
        Called with a short text after each variant.

    Returns
    -------
    dict
        ``{"trips", "folds", "seed", "gnss_setting", "cross_validated": {variant: {"can_speed":
        summary, "gnss_proposed": summary}}, "in_sample_fit": {...},
        "trip_offset_w": {...}}``; a summary holds median, mean and worst accuracy [%].
    """
    from ..io.motives import read_motives_trip
    from ..kinematics import can_kinematics, gnss_kinematics
    from .validation import GNSS_LAG_S, fold_assignment, trip_files

    note = progress or (lambda _msg: None)
    bad = [v for v in variants if v not in VARIANTS]
    if bad or not variants:
        raise ValueError(f"variants must be from {VARIANTS}; got {list(variants)}")
    files = trip_files(data_dir, trip_ids, folds)
    ids = list(files)
    n = len(ids)
    setting = dict(
        gnss_setting
        or {
            "Q": None,
            "acceleration_Q": ((8.0, 4), (18.0, 7), (float("inf"), 10)),
            "gnss_lag_s": GNSS_LAG_S,
            "repair_glitches": False,
        }
    )
    traces = [read_motives_trip(files[t]) for t in ids]
    sources = {
        "can_speed": [_samples(can_kinematics(tr), tr) for tr in traces],
        "gnss_proposed": [_samples(gnss_kinematics(tr, **setting), tr) for tr in traces],
    }
    truth = np.array([float(np.dot(s["P"], s["dt"])) for s in sources["can_speed"]])
    if np.any(truth <= 0):
        raise ValueError("trips with non-positive measured energy cannot be scored")
    fold_of = fold_assignment(n, folds, seed)
    note(f"read {n} trips")

    def acc(est, true):
        return 100.0 * (1.0 - np.abs(est / true - 1.0))

    cv = {}
    for variant in variants:
        cv[variant] = {}
        for src, units in sources.items():
            a = np.zeros(n)
            for k in range(folds):
                train = np.flatnonzero(fold_of != k)
                test = np.flatnonzero(fold_of == k)
                p = _fit(variant, [units[i] for i in train], truth[train])
                model = "baseline" if variant.startswith("energy_objective") else variant
                est = np.array([_energy(model, p, units[i]) for i in test])
                a[test] = acc(est, truth[test])
            cv[variant][src] = _summary(a)
        note(f"{variant} done")

    in_sample = {}
    for variant in ("energy_objective", "energy_objective_robust"):
        in_sample[variant] = {}
        for src, units in sources.items():
            p = _fit(variant, units, truth)
            est = np.array([_energy("baseline", p, s) for s in units])
            in_sample[variant][src] = _summary(acc(est, truth))
    # Trip-level offset of the baseline (CAN speed, fitted on all trips): mean power error.
    units = sources["can_speed"]
    p = _fit("baseline", units, truth)
    dur = np.array([s["dt"].sum() for s in units])
    offset = (np.array([_energy("baseline", p, s) for s in units]) - truth) / dur
    gs = dict(setting)
    if isinstance(gs.get("acceleration_Q"), tuple):
        gs["acceleration_Q"] = [[None if np.isinf(b) else b, q] for b, q in gs["acceleration_Q"]]
    return {
        "trips": n,
        "folds": int(folds),
        "seed": int(seed),
        "gnss_setting": gs,
        "cross_validated": cv,
        "in_sample_fit": in_sample,
        "trip_offset_w": {
            "std": float(np.std(offset)),
            "p10": float(np.percentile(offset, 10)),
            "median": float(np.median(offset)),
            "p90": float(np.percentile(offset, 90)),
        },
        "note": (
            "cross_validated: calibrated on the training folds, scored on the held-out fold; "
            "in_sample_fit: calibrated and scored on the same trips (optimistic); "
            "ambient_hvac reads the temp_c channel and is not a GNSS-only method"
        ),
    }
