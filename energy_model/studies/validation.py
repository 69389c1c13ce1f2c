"""k-fold cross-validation of trip energy on the MOTIVES road trips.

Protocol
--------
* **Truth**: the measured battery energy of each trip, ``E = sum(power_w * 1 s) / 3600``
  [Wh] over its 1 Hz rows (the manifest's ``energy_wh_vi``; net, regeneration subtracted).
* **Folds**: trips are shuffled with ``numpy.random.default_rng(seed).permutation`` and cut
  into ``folds`` nearly equal parts (``numpy.array_split``). Every trip is scored exactly once,
  with a vehicle calibrated on the other folds only.
* **Calibration** (per fold, training trips only): :func:`energy_model.calibration.calibrate`
  on CAN speed and measured battery power (road), mass fixed at 1919 kg.
* **Design settings** of the GNSS methods (velocity queue ``Q``, acceleration queue ``Qa``,
  the timing-glitch filter and the speed scale, below) are chosen per fold **inside the
  training folds**: each candidate is scored on the training trips with that fold's
  vehicle, and the best mean accuracy wins. Candidates and choices are reported; nothing is
  chosen on the scored trips.
  The candidate *list* itself (in particular the speed-banded acceleration queues) was drawn
  up during development from trip-energy errors on half of the trips with a vehicle fitted
  on the other half: a weaker separation than the per-fold choice, stated as such. The GNSS
  lag (0.13 s, the positions' lag behind the CAN channels) and the grade window (100 m) are
  fixed a priori; neither is tuned.
* **Methods**:

  - ``gnss_proposed``: optimal weights (Eq. 3.37) on the along-track distance from positions;
  - ``gnss_two_point``: the two-point difference (Q = 1), the thesis baseline;
  - ``gnss_unbiased``: proposed plus the noise-bias correction;
  - ``can_speed``: the vehicle's own speed channel through the same model (the thesis's
    reference velocity role);
  - ``wh_per_km``: the naive baseline, a constant Wh/km fitted on the training trips
    (``sum E / sum GNSS distance``) times the scored trip's GNSS distance.

  Extra, not selected on anything: ``gnss_proposed_auto`` (automatic Q from the noise
  estimate, glitch filter at 3 MAD).
* **Accuracy** per trip: Eq. 5.1, ``(1 - |E_est - E_true| / E_true) * 100 %``.

Speed scale
-----------
The vehicle is calibrated on the on-board (CAN) speed, but GNSS distances are 0.8-1.5 %
longer than the integrated CAN speed on every trip. The calibrated ``Kv`` and
``Kt`` are therefore referred to the CAN speed scale, and evaluating them with GNSS speeds
over-predicts the rolling (``~ v``) and aerodynamic (``~ v^3``) energy by about 1 and 4 %.
With ``speed_scale`` on, the GNSS speed, acceleration and distance of a scored trip are
multiplied by ``c = sum CAN distance / sum GNSS distance`` over the **training** trips
(which carry both channels; 0.986 on all 104), mapping them onto the calibration's scale;
the grade is kept. Whether to apply it is chosen per fold like the other settings. The idea
was tried on all trips (with a fixed setting, outside this protocol) before it was added to
the candidates: a weaker separation, stated as such.
"""

from __future__ import annotations

import numpy as np

from ..consumption import accuracy_pct
from ..trace import Trace

__all__ = [
    "validate_motives",
    "plot_validation",
    "fold_assignment",
    "trip_files",
    "DEFAULT_Q_CANDIDATES",
    "DEFAULT_QA_CANDIDATES",
    "DEFAULT_GLITCH_CANDIDATES",
    "DEFAULT_SPEED_SCALE_CANDIDATES",
    "MAIN_METHODS",
    "GNSS_LAG_S",
]

# Velocity queue sizes; None = automatic per trip (noise estimate + Algorithm 1, target
# 1 (m/s)^2). The trip energy is far more sensitive to the acceleration queue.
DEFAULT_Q_CANDIDATES = (2, None)
# Acceleration queues: fixed, or banded by speed (below 8 m/s, 8-18 m/s, above 18 m/s).
_BANDS = (8.0, 18.0, float("inf"))
DEFAULT_QA_CANDIDATES = (4, 5, 6, 8) + tuple(
    tuple(zip(_BANDS, qs, strict=True)) for qs in ((4, 6, 10), (4, 6, 12), (4, 7, 10), (5, 6, 8))
)
# None = no glitch filter; a number = Hampel threshold in scaled MADs.
DEFAULT_GLITCH_CANDIDATES = (None, 1.0)
# Map GNSS speeds onto the calibration's (on-board) speed scale, or not.
DEFAULT_SPEED_SCALE_CANDIDATES = (False, True)
MAIN_METHODS = ("gnss_proposed", "gnss_two_point", "gnss_unbiased", "can_speed", "wh_per_km")
GNSS_LAG_S = 0.13


def _summary(acc: np.ndarray) -> dict:
    acc = np.asarray(acc, dtype=float)
    return {
        "median_accuracy_pct": float(np.median(acc)),
        "mean_accuracy_pct": float(np.mean(acc)),
        "worst_accuracy_pct": float(np.min(acc)),
        "share_at_least_97_pct": float(np.mean(acc >= 97.0)),
    }


def _truth_wh(trace: Trace) -> float:
    from ..trip_energy import sample_intervals

    return float(np.dot(trace.channels["power_w"], sample_intervals(trace.time_s)) / 3600.0)


def _acc(est: float, truth: float) -> float:
    return float(accuracy_pct(est, truth))


def fold_assignment(n: int, folds: int, seed: int) -> np.ndarray:
    """Fold of each of ``n`` trips: a seeded shuffle cut into ``folds`` nearly equal parts.

    ``numpy.random.default_rng(seed).permutation(n)`` split by ``numpy.array_split`` (module
    docstring, *Folds*); the model study (:mod:`energy_model.studies.model_study`) uses the
    same folds.

    Parameters
    ----------
    n : int
        Number of trips [-].
    folds : int
        Number of folds [-].
    seed : int
        Seed of the shuffle [-].

    Returns
    -------
    numpy.ndarray
        Fold index ``0 .. folds - 1`` per trip, in trip order.
    """
    perm = np.random.default_rng(seed).permutation(n)
    out = np.empty(n, dtype=int)
    for k, part in enumerate(np.array_split(perm, folds)):
        out[part] = k
    return out


def trip_files(data_dir, trip_ids, folds) -> dict:
    """The trip files to score (all, or ``trip_ids``), checked against the fold count.

    Parameters
    ----------
    data_dir : str or os.PathLike
        The ``motives`` folder (or its ``trips`` folder).
    trip_ids : sequence of str or None
        Trip ids to score; None: every trip of the folder.
    folds : int
        Number of folds, at least 2 and at most the number of trips [-].

    Returns
    -------
    dict of str to pathlib.Path
        Trip id -> file, in id order (the order of ``trip_ids`` when given).
    """
    from ..io.motives import list_motives_trips

    files = list_motives_trips(data_dir)
    if trip_ids is not None:
        trip_ids = [str(t) for t in trip_ids]
        missing = [t for t in trip_ids if t not in files]
        if missing:
            raise ValueError(f"trip_ids: not in {data_dir}: {missing}")
        files = {t: files[t] for t in trip_ids}
    if isinstance(folds, bool) or not isinstance(folds, (int, np.integer)) or folds < 2:
        raise ValueError(f"folds must be an integer >= 2, got {folds!r}")
    if len(files) < folds:
        raise ValueError(f"folds={folds} needs at least {folds} trips; found {len(files)}")
    return files


def validate_motives(
    data_dir,
    *,
    folds: int = 5,
    seed: int = 0,
    trip_ids=None,
    q_candidates=DEFAULT_Q_CANDIDATES,
    qa_candidates=DEFAULT_QA_CANDIDATES,
    glitch_candidates=DEFAULT_GLITCH_CANDIDATES,
    speed_scale_candidates=DEFAULT_SPEED_SCALE_CANDIDATES,
    gnss_lag_s: float = GNSS_LAG_S,
    grade_window_m: float = 100.0,
    compare_sources: bool = True,
    progress=None,
) -> dict:
    """Cross-validate trip-energy estimation on MOTIVES road trips (module docstring).

    Parameters
    ----------
    data_dir : str or os.PathLike
        The ``motives`` folder (with ``trips/``, and ``lab/`` + ``manifest.csv`` for the
        calibration-source comparison).
    folds : int
        Number of folds, ``2 <= folds <= number of trips`` [-].
    seed : int
        Seed of the fold shuffle [-].
    trip_ids : sequence of str, optional
        Subset of trip ids (default: all trips in the folder).
    q_candidates : sequence of (int or None)
        Velocity queue sizes the training folds choose from (None: automatic per trip,
        :func:`energy_model.noise.auto_queue_size`).
    qa_candidates : sequence of (int or schedule)
        Acceleration queues the training folds choose from: sizes >= 2, or speed-banded
        schedules ``((max_speed_mps, Qa), ..., (inf, Qa))`` (see
        :func:`energy_model.kinematics.gnss_kinematics`).
    glitch_candidates : sequence of (float or None)
        Timing-glitch filter settings the training folds choose from.
    speed_scale_candidates : sequence of bool
        Whether the GNSS kinematics are mapped onto the calibration's speed scale (module
        docstring, *Speed scale*); the training folds choose.
    gnss_lag_s : float
        Position latency against the power channel [s].
    grade_window_m : float
        Elevation smoothing length [m].
    compare_sources : bool
        Also score vehicles calibrated on the lab tests and on lab + road.
    progress : callable, optional
        Called with a short text after each step (the command line prints it to stderr).

    Returns
    -------
    dict
        ``{"trips", "folds", "seed", "truth", "methods": {name: {"median_accuracy_pct",
        "mean_accuracy_pct", "worst_accuracy_pct", ...}}, "per_trip": [...],
        "fold_settings": [...], "calibration_sources": {...}, "goal": {...}}``.
    """
    from ..calibration import calibrate
    from ..io.motives import read_lab_tests, read_motives_trip
    from ..kinematics import (
        along_track,
        along_track_kinematics,
        can_kinematics,
        gnss_distance_m,
        project_trace,
        rescale_kinematics,
    )
    from ..trip_energy import energy_from_kinematics

    note = progress or (lambda _msg: None)
    files = trip_files(data_dir, trip_ids, folds)
    ids = list(files)
    n = len(ids)
    q_candidates = tuple(None if q is None else int(q) for q in q_candidates)
    if not q_candidates or any(q is not None and q < 1 for q in q_candidates):
        raise ValueError(f"q_candidates must be positive integers or None, got {q_candidates!r}")
    qa_candidates = tuple(
        int(q) if isinstance(q, (int, np.integer)) else tuple(tuple(p) for p in q)
        for q in qa_candidates
    )
    if not qa_candidates or any(isinstance(q, int) and q < 2 for q in qa_candidates):
        raise ValueError(f"qa_candidates must be integers >= 2 or schedules, got {qa_candidates!r}")
    glitch_candidates = tuple(glitch_candidates)
    if not glitch_candidates:
        raise ValueError("glitch_candidates is empty")
    speed_scale_candidates = tuple(speed_scale_candidates)
    if not speed_scale_candidates or any(
        not isinstance(f, (bool, np.bool_)) for f in speed_scale_candidates
    ):
        raise ValueError(f"speed_scale_candidates must be booleans, got {speed_scale_candidates!r}")

    traces = [read_motives_trip(files[t]) for t in ids]
    truth = np.array([_truth_wh(tr) for tr in traces])
    if np.any(truth <= 0):
        bad = [ids[i] for i in np.flatnonzero(truth <= 0)]
        raise ValueError(f"trips with non-positive measured energy cannot be scored: {bad}")
    # Each trace is projected once; its along-track distance once per glitch setting.
    tracks = [project_trace(tr) for tr in traces]
    dist = np.array([gnss_distance_m(tk) for tk in tracks])
    note(f"read {n} trips")
    along_by_glitch = {}

    def gkin(i, Q, Qa, glitch):
        if (i, glitch) not in along_by_glitch:
            along_by_glitch[i, glitch] = along_track(
                tracks[i],
                gnss_lag_s=gnss_lag_s,
                repair_glitches=glitch is not None,
                glitch_threshold=3.0 if glitch is None else float(glitch),
            )
        return along_track_kinematics(
            along_by_glitch[i, glitch], Q=Q, acceleration_Q=Qa, grade_window_m=grade_window_m
        )

    # Kinematics depend on the positions only, not on the vehicle: compute each setting once.
    # A setting is (Q, Qa, glitch); Q None = automatic per trip.
    proposed_settings = [
        (q, qa, g) for q in q_candidates for qa in qa_candidates for g in glitch_candidates
    ]
    kin_prop = {s: [gkin(i, *s) for i in range(n)] for s in proposed_settings}
    kin_two = {g: [gkin(i, 1, 2, g) for i in range(n)] for g in glitch_candidates}
    kin_auto = [gkin(i, None, None, 3.0) for i in range(n)]
    along_by_glitch.clear()
    kin_can = [can_kinematics(tr, grade_window_m=grade_window_m) for tr in traces]
    note("kinematics done")

    fold_of = fold_assignment(n, folds, seed)

    def energies(kins, vehicle, method, rows, scale=1.0):
        return np.array(
            [
                energy_from_kinematics(
                    rescale_kinematics(kins[i], scale), vehicle, method
                ).energy_wh
                for i in rows
            ]
        )

    def accs(pred, rows):
        return np.array([_acc(p, truth[i]) for p, i in zip(pred, rows, strict=True)])

    pred = {m: np.full(n, np.nan) for m in (*MAIN_METHODS, "gnss_proposed_auto")}
    chosen_q = np.zeros(n, dtype=int)
    fold_settings = []
    src_pred: dict[str, dict[str, np.ndarray]] = {}
    lab_vehicle = None
    lab_units = []
    if compare_sources:
        lab_units = read_lab_tests(data_dir)
        if lab_units:
            lab_vehicle = calibrate(lab_units).vehicle
            note(f"lab calibration on {len(lab_units)} tests")
        for src in ("lab", "road", "both"):
            src_pred[src] = {m: np.full(n, np.nan) for m in ("can_speed", "gnss_proposed")}

    for k in range(folds):
        test = np.flatnonzero(fold_of == k)
        train = np.flatnonzero(fold_of != k)
        cal = calibrate([traces[i] for i in train], grade_window_m=grade_window_m)
        vehicle = cal.vehicle
        # Calibration speed (on-board) per GNSS speed, from the training trips' distances.
        scale_fold = float(cal.gnss_speed_scale)

        def scale_of(flag, scale_fold=scale_fold):
            return scale_fold if flag else 1.0

        def select(kin_by_setting, method, vehicle=vehicle, train=train):
            best, best_score = None, -np.inf
            scores = {}
            for setting, kins in kin_by_setting.items():
                for flag in speed_scale_candidates:
                    est = energies(kins, vehicle, method, train, scale_of(flag))
                    score = float(np.mean(accs(est, train)))
                    scores[str((setting, bool(flag)))] = score
                    if score > best_score:
                        best, best_score = (setting, bool(flag)), score
            return best, scores

        def predict(kin_by_setting, choice, method, veh=vehicle, test=test):
            setting, flag = choice
            return energies(kin_by_setting[setting], veh, method, test, scale_of(flag))

        s_prop, sc_prop = select(kin_prop, "proposed")
        s_unb, sc_unb = select(kin_prop, "unbiased")
        s_two, sc_two = select(kin_two, "two_point")
        pred["gnss_proposed"][test] = predict(kin_prop, s_prop, "proposed")
        pred["gnss_unbiased"][test] = predict(kin_prop, s_unb, "unbiased")
        pred["gnss_two_point"][test] = predict(kin_two, s_two, "two_point")
        pred["can_speed"][test] = energies(kin_can, vehicle, "can_speed", test)
        pred["gnss_proposed_auto"][test] = energies(kin_auto, vehicle, "proposed", test)
        wh_per_m = truth[train].sum() / dist[train].sum()
        pred["wh_per_km"][test] = wh_per_m * dist[test]
        chosen_q[test] = [kin_prop[s_prop[0]][i].Q for i in test]
        fold_settings.append(
            {
                "fold": k,
                "test_trips": [ids[i] for i in test],
                "vehicle": vehicle.model_dump(),
                "wh_per_km": float(wh_per_m * 1000.0),
                "speed_scale": scale_fold,
                "gnss_proposed": _setting_dict(*s_prop),
                "gnss_unbiased": _setting_dict(*s_unb),
                "gnss_two_point": {"glitch_threshold": s_two[0], "speed_scale": s_two[1]},
                "training_mean_accuracy_pct": {
                    "gnss_proposed": sc_prop,
                    "gnss_unbiased": sc_unb,
                    "gnss_two_point": sc_two,
                },
            }
        )
        if compare_sources:
            vehicles = {"road": vehicle}
            if lab_vehicle is not None:
                vehicles["lab"] = lab_vehicle
                vehicles["both"] = calibrate(
                    [traces[i] for i in train] + lab_units, grade_window_m=grade_window_m
                ).vehicle
                fold_settings[-1]["vehicle_both"] = vehicles["both"].model_dump()
            for src, veh in vehicles.items():
                src_pred[src]["can_speed"][test] = energies(kin_can, veh, "can_speed", test)
                src_pred[src]["gnss_proposed"][test] = predict(kin_prop, s_prop, "proposed", veh)
        note(f"fold {k + 1}/{folds} done")

    rows = np.arange(n)
    acc = {m: accs(p, rows) for m, p in pred.items()}
    methods = {m: _summary(acc[m]) for m in pred}
    per_trip = []
    for i in rows:
        per_trip.append(
            {
                "trip": ids[i],
                "fold": int(fold_of[i]),
                "measured_wh": float(truth[i]),
                "gnss_distance_m": float(dist[i]),
                "Q": int(chosen_q[i]),
                "predicted_wh": {m: float(pred[m][i]) for m in pred},
                "accuracy_pct": {m: float(acc[m][i]) for m in pred},
            }
        )
    sources = {}
    for src, d in src_pred.items():
        if np.all(np.isfinite(d["can_speed"])):
            sources[src] = {m: _summary(accs(p, rows)) for m, p in d.items()}
    gnss_best = max(
        ("gnss_proposed", "gnss_unbiased"), key=lambda m: methods[m]["median_accuracy_pct"]
    )
    goal = {
        "median_at_least_97": methods["gnss_proposed"]["median_accuracy_pct"] >= 97.0,
        "worst_at_least_85": methods["gnss_proposed"]["worst_accuracy_pct"] >= 85.0,
        "within_1_point_of_can_speed": abs(
            methods["gnss_proposed"]["median_accuracy_pct"]
            - methods["can_speed"]["median_accuracy_pct"]
        )
        <= 1.0,
        "best_gnss_method_by_median": gnss_best,
    }
    return {
        "trips": n,
        "folds": int(folds),
        "methods": {m: methods[m] for m in (*MAIN_METHODS, "gnss_proposed_auto")},
        "seed": int(seed),
        "truth": "sum(power_w * 1 s) / 3600 per trip [Wh] (V*I, net of regeneration)",
        "accuracy": "Eq. 5.1: (1 - |E_est - E_true| / E_true) * 100",
        "settings": {
            "gnss_lag_s": float(gnss_lag_s),
            "grade_window_m": float(grade_window_m),
            "q_candidates": list(q_candidates),
            "qa_candidates": [
                _setting_dict((None, q, None))["acceleration_Q"] for q in qa_candidates
            ],
            "glitch_candidates": list(glitch_candidates),
            "speed_scale_candidates": [bool(f) for f in speed_scale_candidates],
            "calibration": "road trips of the training folds, CAN speed, mass fixed 1919 kg",
            "selection": (
                "Q, Qa, glitch filter and speed scale per fold by mean accuracy on training trips"
            ),
        },
        "goal": goal,
        "calibration_sources": sources,
        "fold_settings": fold_settings,
        "per_trip": per_trip,
    }


def _setting_dict(setting, speed_scale=None) -> dict:
    q, qa, glitch = setting
    if not isinstance(qa, int):
        qa = [[None if u == float("inf") else u, k] for u, k in qa]
    out = {"Q": "auto" if q is None else q, "acceleration_Q": qa, "glitch_threshold": glitch}
    if speed_scale is not None:
        out["speed_scale"] = bool(speed_scale)
    return out


def plot_validation(result: dict, path) -> None:
    """PNG of predicted against measured trip energy per method, and accuracy per trip.

    Parameters
    ----------
    result : dict
        Output of :func:`validate_motives`.
    path : str or os.PathLike
        Output file (PNG).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = result["per_trip"]
    meas = np.array([r["measured_wh"] for r in rows])
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(13, 6))
    styles = {
        "can_speed": ("k", "o"),
        "gnss_proposed": ("tab:blue", "s"),
        "gnss_unbiased": ("tab:green", "^"),
        "gnss_two_point": ("tab:red", "x"),
        "wh_per_km": ("tab:orange", "+"),
    }
    for m, (c, mk) in styles.items():
        p = np.array([r["predicted_wh"][m] for r in rows])
        s = result["methods"][m]
        lab = (
            f"{m} (median {s['median_accuracy_pct']:.1f} %, worst {s['worst_accuracy_pct']:.1f} %)"
        )
        ax1.scatter(meas, p, s=18, c=c, marker=mk, label=lab, alpha=0.75)
        acc = np.sort([r["accuracy_pct"][m] for r in rows])
        ax2.plot(acc, np.arange(1, acc.size + 1) / acc.size, c=c, label=m)
    top = max(max(max(r["predicted_wh"][m] for m in styles) for r in rows), meas.max(), 1.0)
    lim = [0, min(top, 2.0 * meas.max()) * 1.05]
    ax1.plot(lim, lim, "k--", lw=1)
    ax1.set_xlim(lim)
    ax1.set_ylim(lim)
    ax1.set_xlabel("measured trip energy, sum V*I [Wh]")
    ax1.set_ylabel("predicted trip energy [Wh]")
    ax1.set_title(
        f"MOTIVES road trips, {result['trips']} trips, {result['folds']}-fold cross-validation"
    )
    ax1.legend(fontsize=8, loc="upper left")
    ax2.set_xlim(max(50.0, min(min(r["accuracy_pct"].values()) for r in rows) - 2), 100.5)
    ax2.axvline(97, color="grey", ls=":", lw=1)
    ax2.axvline(85, color="grey", ls=":", lw=1)
    ax2.set_xlabel("trip-energy accuracy, Eq. 5.1 [%]")
    ax2.set_ylabel("share of trips with accuracy <= x")
    ax2.set_title("accuracy distribution (held-out trips)")
    ax2.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
