"""Speed error of GNSS velocity estimators on the GSDC phone drives, against the SPAN reference.

Data: ``gsdc/<drive>/<phone>_chipset.nmea.gz`` (phone chipset fixes, 1 Hz) and
``gsdc/<drive>/SPAN_<phone>_10Hz.nmea.gz`` (NovAtel SPAN reference, 10 Hz), paired by
:func:`list_gsdc_pairs`.

Method
------
1. Both logs are read with :func:`energy_model.io.nmea.read_nmea` (positions from GGA, UTC
   from GGA with the RMC date; the SPAN RMC checksums are wrong and ignored). Phone and
   reference positions go to one local East-North plane (:func:`energy_model.gnss.
   geodetic_to_enu`, origin the first phone fix, heights ignored: horizontal speed only).
2. **Gaps.** The phone log is split into gap-free segments where successive fixes are
   ``dt = 1 s`` apart (the Pixel 4 logs have two 2 s gaps per drive). Every estimator runs on
   each segment separately, so no queue or filter window straddles a gap.
3. **Estimators**, each giving a horizontal velocity vector, then the ground speed
   ``|v| = sqrt(ve^2 + vn^2)`` (:func:`energy_model.gnss.ground_speed`; by default without
   a noise correction, with ``speed_noise_correction=True`` the norm's upward bias is removed
   with ``sigma_v`` the predicted velocity std of each queue; the same for every method):

   * ``proposed_q<Q>``: :func:`energy_model.velocity.velocity_series` per axis with queue Q;
   * ``two_point``: :func:`energy_model.velocity.two_point_velocity` (the same as Q = 1);
   * ``savgol_p<k>_w<w>``: ``scipy.signal.savgol_filter(x, w, k, deriv=1)`` per axis, a
     centred (non-causal) filter;
   * ``auto``: ``velocity_series`` at the queue chosen by
     :func:`energy_model.noise.auto_queue_size` from the phone positions alone (longest
     gap-free segment), with the criterion given (default ``criterion="mse"``,
     ``reference="centre"``: the least predicted mean squared velocity error at the queue
     centre, where the estimate is scored; noise from cubic local fits);
   * ``auto_variance``: the same with ``criterion="variance"`` (Algorithm 1 generalised:
     smallest Q whose predicted noise variance meets ``target_velocity_variance``; noise from
     straight-line fits), the behaviour before the MSE criterion;
   * ``auto_doppler``: ``velocity_series`` at the Q of ``qs`` whose speed is closest (RMS)
     to the phone's own RMC speed over ground (a Doppler measurement) at the estimate's
     effective time, on the scored epochs (:func:`energy_model.noise.
     reference_queue_size`; the RMC speed at the queue centre by kernels exact for cubics
     with the same white-noise gain for odd and even Q). If the Doppler error ``d`` is
     independent of the estimate's error, ``E|v_hat - v_dop|^2 = MSE(Q) + var(d)``: the
     MSE-optimal Q, from the phone log alone and without a noise model;
   * ``phone_rmc_speed``: the phone's own RMC speed over ground (Doppler), for context.

4. **Time alignment.** Times are UTC from the logs (the phone stamps lie within 0.1 s of
   the reference, 0.17 s for the MTV-2 Pixel 4 XL; no shift is applied). Each
   estimate is compared with the reference speed *at the time the estimate refers to*: the
   queue of ``velocity_series`` is a least-squares slope over samples ``i-Q..i`` and refers to
   the queue centre ``t_i - Q dt / 2`` (a lag of Q/2 samples; the two-point difference at
   ``t_i - dt/2``); a centred Savitzky-Golay estimate refers to ``t_i``; the RMC speed to
   ``t_i``. For the proposed estimator the error at the newest sample ``t_i`` is also given
   (``rmse_at_newest_mps``), to show what ignoring the lag costs.
5. **Reference speed.** SPAN velocity by the centred difference over ``+-0.5 s``
   (``(x_{k+5} - x_{k-5}) / (t_{k+5} - t_{k-5})``, stamped at the mid time), its norm
   interpolated linearly to each estimate's time.
6. **Scored epochs.** The same epochs for every method of one phone: those whose queue or
   window (up to the longest used) lies inside one gap-free segment and whose time lies within
   the reference. ``rmse_mps`` and ``bias_mps`` (mean of estimate minus reference) over them,
   standstill included; ``rmse_moving_mps`` where the reference speed exceeds 1 m/s.

7. **The automatic choice of the check** (``auto_choice`` of :func:`run_gsdc_check`) is the
   reference-speed choice ``auto_doppler`` when the phone log carries a receiver speed (RMC
   speed over ground on every fix), otherwise the noise-only choice ``auto``
   (``criterion="mse"``); the summary reports it and each of the two on its own
   (``auto_reference_speed``, ``auto_noise_only``).

Figures (``run_gsdc_check`` on the four phones, Q = 1..20; RMSE ratio to the best Q):

======================  ======  =========================  ==========================
drive / phone           best Q  reference speed: Q, ratio  noise-only (mse): Q, ratio
======================  ======  =========================  ==========================
MTV-1 Pixel 4 XL Mod.   4       4, 1.000                   3, 1.049
MTV-1 Pixel 4           5       5, 1.000                   9, 1.659
MTV-2 Pixel 4 XL        13      9, 1.072                   16, 1.018
MTV-2 Pixel 4           6       6, 1.000                   9, 1.173
======================  ======  =========================  ==========================

With plain linear interpolation of the RMC speed at the queue centre the reference-speed
choice was 5, 5, 9, 5 (ratios 1.035, 1.000, 1.072, 1.006): interpolation halves a white
Doppler noise for odd Q only, which favoured odd queues (the RMS difference zig-zagged with
the parity of Q). On the MTV-2 Pixel 4 XL the independence assumption fails: its RMC speed
error (0.71 m/s RMS against SPAN, the largest of the four) correlates with the queue's
speed error (correlation 0.5-0.6; ``E[e d]`` falls from 0.41 to 0.25 (m/s)^2 between Q = 5
and 13), so ``-2 E[e d]`` favours short queues and the choice stops at 9 against a best of 13.

**Why the noise-only choice overshoots on the Pixel 4 phones** (MTV-1: 9 against 5; MTV-2: 9
against 6). Compared with the truth-derived position error (phone fix minus SPAN at the fix
time, longest gap-free segment): (a) the noise model over-predicts the velocity noise of the
queues. The fit reads the phone error as a pure random walk (MTV-1 Pixel 4: ``sigma_w = 0``,
``q = 0.197 m^2/s``; the same estimator on the true error gives 0.13 m and 0.133 m^2/s, so
the estimate is consistent), but the error's steps are negatively correlated (lag 1: -0.24,
lag 2: -0.40; 0 for a random walk), so the actual velocity noise variance of the queue falls
much faster: per axis 0.0054 against 0.042 (m/s)^2 predicted at Q = 5, 0.0013 against 0.024
at Q = 9. (b) The predicted model (lag/curvature) error is too flat: the jerk power measured
by cubic fits over ``Q + 2`` samples falls as the window grows, and the running maximum holds
it at 0.0275 (m/s)^2 for Q = 3..8, against a truth-derived model error (true MSE minus actual
noise) of 0.017 at Q = 5 and 0.061 at Q = 9. (b) decides: with the predicted noise and the
truth-derived model error the MSE minimiser would be the best Q on both Pixel 4 phones (5 and
6), with the actual noise and the predicted model error it would still be 8. No fix from the
trace alone was found that holds on all four phones: measuring the motion power at one fixed
fine window (6-7 samples) instead brings both Pixel 4 phones within 4 % but sends the MTV-2
Pixel 4 XL (white error of 0.95 m) from 1.02 to 1.5-1.7. Hence the reference speed as the
automatic choice wherever the log has one.

A Savitzky-Golay filter of order 1 or 2 with an odd window ``Q+1``, evaluated at the window
centre, *is* the proposed estimator (the least-squares slope; the quadratic term is even and
does not change the slope at the centre), so ``savgol_p2_w<Q+1>`` equals ``proposed_q<Q>``
compared at its effective time, which checks the alignment. Order 3 is a different filter.
"""

from __future__ import annotations

import functools
import os
from pathlib import Path

import numpy as np

__all__ = ["speed_error_study", "run_gsdc_check", "list_gsdc_pairs"]

REFERENCE_HALF_SPAN_S = 0.5  # [s] half span of the centred difference on the 10 Hz reference
TARGET_GRID = (4.0, 2.0, 1.4, 1.0, 0.7, 0.5, 0.35, 0.25, 0.18, 0.12)  # [(m/s)^2]
MOVING_SPEED_MPS = 1.0  # [m/s] threshold of the "moving" subset
_SEGMENT_TOLERANCE_S = 1e-3  # [s] a step of dt +- this continues a segment


def list_gsdc_pairs(data_dir) -> list[tuple[str, str, Path, Path]]:
    """Phone logs with their SPAN 10 Hz reference: ``(drive, phone, phone_path, span_path)``.

    Parameters
    ----------
    data_dir : str or os.PathLike
        The ``gsdc`` folder (one sub-folder per drive).
    """
    root = Path(data_dir)
    if not root.is_dir():
        raise ValueError(f"data_dir: not a directory: {str(root)!r}")
    pairs = []
    for drive in sorted(p for p in root.iterdir() if p.is_dir()):
        for phone_file in sorted(drive.glob("*_chipset.nmea*")):
            phone = phone_file.name.split("_chipset")[0]
            refs = sorted(drive.glob(f"SPAN_{phone}_10Hz.nmea*"))
            if refs:
                pairs.append((drive.name, phone, phone_file, refs[0]))
    if not pairs:
        raise ValueError(
            f"data_dir: no '<phone>_chipset.nmea' with a SPAN 10 Hz reference in {root}"
        )
    return pairs


@functools.lru_cache(maxsize=16)
def _read_log(path: str, mtime_ns: int, size: int):
    from ..io.nmea import read_nmea

    return read_nmea(path)


def _read_cached(path):
    """``read_nmea`` of a log, cached on (path, modification time, size)."""
    st = os.stat(path)
    return _read_log(str(path), st.st_mtime_ns, st.st_size)


def _segments(time_s: np.ndarray, dt: float) -> list[np.ndarray]:
    """Index arrays of the maximal runs with successive steps of ``dt``."""
    step_ok = np.abs(np.diff(time_s) - dt) <= _SEGMENT_TOLERANCE_S
    breaks = np.flatnonzero(~step_ok) + 1
    return np.split(np.arange(time_s.shape[0]), breaks)


def _reference_speed(time_s, east_m, north_m):
    """Centred-difference speed of the reference and its time stamps (module docstring, 5)."""
    dt_med = float(np.median(np.diff(time_s)))
    h = max(1, int(round(REFERENCE_HALF_SPAN_S / dt_med)))
    t0, t1 = time_s[: -2 * h], time_s[2 * h :]
    span = t1 - t0
    ve = (east_m[2 * h :] - east_m[: -2 * h]) / span
    vn = (north_m[2 * h :] - north_m[: -2 * h]) / span
    ok = np.abs(span - 2 * h * dt_med) < 0.5 * dt_med  # no reference gap inside the span
    return 0.5 * (t0 + t1)[ok], np.hypot(ve, vn)[ok]


def _stats(err: np.ndarray, ref: np.ndarray) -> dict:
    moving = ref > MOVING_SPEED_MPS
    return {
        "rmse_mps": float(np.sqrt(np.mean(err * err))),
        "bias_mps": float(np.mean(err)),
        "n": int(err.size),
        "rmse_moving_mps": float(np.sqrt(np.mean(err[moving] ** 2))) if moving.any() else None,
    }


def _check_qs(qs) -> list[int]:
    try:
        out = [int(q) for q in qs]
    except (TypeError, ValueError):
        raise ValueError(f"qs must be an iterable of positive integers, got {qs!r}") from None
    if not out or any(q < 1 or q != float(x) for q, x in zip(out, qs, strict=True)):
        raise ValueError(f"qs must be a non-empty iterable of positive integers, got {qs!r}")
    return sorted(set(out))


def _study_pair(
    phone_path,
    span_path,
    qs,
    savgol,
    target_velocity_variance,
    noise_window,
    target_grid,
    criterion,
    speed_noise_correction,
):
    from scipy.signal import savgol_filter

    from ..gnss import geodetic_to_enu, ground_speed
    from ..noise import auto_queue_size, reference_queue_size
    from ..velocity import two_point_velocity, velocity_series

    phone = _read_cached(phone_path)
    span = _read_cached(span_path)
    origin = (float(phone.lat_deg[0]), float(phone.lon_deg[0]))
    pe, pn, _ = geodetic_to_enu(phone.lat_deg, phone.lon_deg, origin=origin)
    re, rn, _ = geodetic_to_enu(span.lat_deg, span.lon_deg, origin=origin)
    ref_t, ref_speed = _reference_speed(span.time_s, re, rn)
    dt = 1.0
    t = phone.time_s
    P = np.column_stack([pe, pn])
    segs = _segments(t, dt)
    longest = max(segs, key=len)

    q_auto, noise = auto_queue_size(
        P[longest], dt, target_velocity_variance, max_window=noise_window, criterion=criterion
    )
    q_var, noise_var = auto_queue_size(
        P[longest], dt, target_velocity_variance, max_window=noise_window, criterion="variance"
    )

    def sigma_v(Q):
        # predicted std of each velocity component at queue Q (noise of the automatic choice)
        return float(np.sqrt(noise.velocity_variance(Q))) if speed_noise_correction else None

    # Estimates: name -> (per-sample speed, per-sample reference time offset, lookback, ahead)
    methods: dict[str, tuple] = {}

    def proposed(Q):
        speed = np.full(t.shape, np.nan)
        for s in segs:
            if len(s) >= Q + 1:
                v = velocity_series(P[s], dt, Q)
                speed[s] = ground_speed(v[:, 0], v[:, 1], sigma_v(Q))
        return speed

    for Q in qs:
        methods[f"proposed_q{Q}"] = (proposed(Q), Q * dt / 2.0, Q, 0)
    methods["auto"] = (proposed(q_auto), q_auto * dt / 2.0, q_auto, 0)
    methods["auto_variance"] = (proposed(q_var), q_var * dt / 2.0, q_var, 0)
    two = np.full(t.shape, np.nan)
    for s in segs:
        if len(s) >= 2:
            v = two_point_velocity(P[s], dt)
            two[s] = ground_speed(v[:, 0], v[:, 1], sigma_v(1))
    methods["two_point"] = (two, dt / 2.0, 1, 0)
    for order, window in savgol:
        speed = np.full(t.shape, np.nan)
        for s in segs:
            if len(s) >= window:
                v = savgol_filter(P[s], window, order, deriv=1, delta=dt, axis=0)
                speed[s] = ground_speed(v[:, 0], v[:, 1])
        h = window // 2
        methods[f"savgol_p{order}_w{window}"] = (speed, 0.0, h, h)
    if "speed_mps" in phone.channels:
        methods["phone_rmc_speed"] = (phone.channels["speed_mps"], 0.0, 0, 0)

    back = max(m[2] for m in methods.values())
    ahead = max(m[3] for m in methods.values())
    pos = np.empty(t.shape, dtype=int)  # index within its segment
    seg_len = np.empty(t.shape, dtype=int)
    for s in segs:
        pos[s] = np.arange(len(s))
        seg_len[s] = len(s)
    common = (pos >= back) & (pos < seg_len - ahead)
    for _speed, offset, _, _ in methods.values():
        te = t - offset
        common &= (te >= ref_t[0]) & (te <= ref_t[-1])
    if not common.any():
        raise ValueError(f"{phone_path}: no epoch overlaps the reference with full windows")

    results = {}
    for name, (speed, offset, _, _) in methods.items():
        te = t[common] - offset
        ref = np.interp(te, ref_t, ref_speed)
        err = speed[common] - ref
        stats = _stats(err, ref)
        if name.startswith("proposed_q") or name.startswith("auto"):
            ref_now = np.interp(t[common], ref_t, ref_speed)
            stats["rmse_at_newest_mps"] = float(np.sqrt(np.mean((speed[common] - ref_now) ** 2)))
            stats["lag_s"] = float(offset)
        results[name] = stats
    results["auto"]["q"] = int(q_auto)
    results["auto"]["criterion"] = criterion
    results["auto_variance"]["q"] = int(q_var)

    # Automatic Q from the phone log alone, referenced to its own Doppler speed: the Q whose
    # speed is closest (RMS) to the RMC speed over ground at the estimate's effective time
    # (energy_model.noise.reference_queue_size), on the scored epochs.
    q_doppler, doppler_rms = None, None
    rmc = phone.channels.get("speed_mps")
    if rmc is not None and np.all(np.isfinite(rmc)) and np.all(rmc >= 0):
        q_doppler, doppler_rms = reference_queue_size(
            P, dt, rmc, qs=qs, reference="centre", time_s=t, epochs=common
        )
        results["auto_doppler"] = {
            **results[f"proposed_q{q_doppler}"],
            "q": int(q_doppler),
            "rms_difference_to_doppler_mps": doppler_rms[q_doppler],
        }

    best_q = min(qs, key=lambda q: results[f"proposed_q{q}"]["rmse_mps"])
    best = results[f"proposed_q{best_q}"]["rmse_mps"]
    # The check's automatic choice: referenced to the receiver's own speed when the log has
    # one (unbiased for the MSE-optimal Q, no noise model), else the noise-only criterion.
    if q_doppler is not None:
        choice_source, choice = "reference_speed", results["auto_doppler"]
    else:
        choice_source, choice = f"noise_{criterion}", results["auto"]
    sg_names = [k for k in results if k.startswith("savgol_")]
    best_sg = min(sg_names, key=lambda k: results[k]["rmse_mps"]) if sg_names else None

    # The automatic choice over a grid of targets; each compared with the best Q of ``qs``
    # on identical epochs (those valid for its own queue as well).
    by_target = []
    for target in target_grid:
        q, nz = auto_queue_size(
            P[longest], dt, target, max_window=noise_window, criterion="variance"
        )
        speed_q = proposed(q) if q not in qs else methods[f"proposed_q{q}"][0]
        mask = common & (pos >= q) & ((t - q * dt / 2.0) >= ref_t[0])

        def rmse(speed, offset, mask=mask):
            te = t[mask] - offset
            return float(np.sqrt(np.mean((speed[mask] - np.interp(te, ref_t, ref_speed)) ** 2)))

        own = rmse(speed_q, q * dt / 2.0)
        best_here = min(rmse(methods[f"proposed_q{k}"][0], k * dt / 2.0) for k in qs)
        by_target.append(
            {
                "target_velocity_variance": float(target),
                "q": int(q),
                "rmse_mps": own,
                "best_rmse_mps": best_here,
                "rmse_ratio_to_best": own / best_here,
                "n": int(mask.sum()),
            }
        )

    return {
        "phone_file": Path(phone_path).name,
        "reference_file": Path(span_path).name,
        "n_fixes": int(len(t)),
        "n_gaps": int(len(segs) - 1),
        "n_scored": int(common.sum()),
        "methods": results,
        "best_q": int(best_q),
        "best_rmse_mps": float(best),
        "best_savgol": best_sg,
        "auto_criterion": criterion,
        "auto_q": int(q_auto),
        "auto_rmse_ratio_to_best": results["auto"]["rmse_mps"] / best,
        "auto_within_10pct_of_best": bool(results["auto"]["rmse_mps"] <= 1.10 * best),
        "auto_variance_q": int(q_var),
        "auto_variance_rmse_ratio_to_best": results["auto_variance"]["rmse_mps"] / best,
        "speed_noise_correction": bool(speed_noise_correction),
        "auto_doppler_q": q_doppler,
        "auto_doppler_rmse_ratio_to_best": (
            results["auto_doppler"]["rmse_mps"] / best if q_doppler is not None else None
        ),
        "auto_doppler_within_10pct_of_best": (
            bool(results["auto_doppler"]["rmse_mps"] <= 1.10 * best)
            if q_doppler is not None
            else None
        ),
        "auto_doppler_rms_by_q": (
            {str(q): float(v) for q, v in doppler_rms.items()} if doppler_rms else None
        ),
        "auto_choice_source": choice_source,
        "auto_choice_q": int(choice["q"]),
        "auto_choice_rmse_mps": float(choice["rmse_mps"]),
        "auto_choice_rmse_ratio_to_best": float(choice["rmse_mps"]) / best,
        "auto_choice_within_10pct_of_best": bool(choice["rmse_mps"] <= 1.10 * best),
        "noise": {
            "sigma_white_m": float(noise.sigma_white_m),
            "random_walk_m2ps": float(noise.random_walk_m2ps),
            "sigma_detrended_m": float(noise.sigma_detrended_m),
            "noise_window": int(noise.max_window),
            "fit_degree": int(noise.fit_degree),
            "target_velocity_variance": float(target_velocity_variance),
            "variance_criterion_noise": {
                "sigma_white_m": float(noise_var.sigma_white_m),
                "random_walk_m2ps": float(noise_var.random_walk_m2ps),
                "fit_degree": int(noise_var.fit_degree),
            },
        },
        "auto_by_target": by_target,
    }


def speed_error_study(
    data_dir,
    *,
    qs=range(1, 11),
    drives=None,
    phones=None,
    savgol_windows=(5, 7, 9, 11, 13, 15, 21),
    savgol_orders=(2, 3),
    target_velocity_variance: float = 1.0,
    noise_window: int = 12,
    target_grid=TARGET_GRID,
    criterion: str = "mse",
    speed_noise_correction: bool = False,
) -> dict:
    """Speed error (RMSE, bias) of velocity estimators per GSDC drive and phone.

    Parameters
    ----------
    data_dir : str or os.PathLike
        The ``gsdc`` folder.
    qs : iterable of int
        Queue sizes of the proposed estimator [-].
    drives, phones : iterable of str or None
        Restrict to these drive folders / phone names (``None``: all).
    savgol_windows : iterable of int
        Odd window lengths of ``scipy.signal.savgol_filter`` [samples].
    savgol_orders : iterable of int
        Polynomial orders of the Savitzky-Golay filters (each below the window length).
    target_velocity_variance : float
        Target of :func:`energy_model.noise.auto_queue_size` [(m/s)^2] (its default, 1).
    noise_window : int
        ``max_window`` of the noise estimate [samples] (its default, 12).
    target_grid : iterable of float
        Targets [(m/s)^2] at which the variance criterion is also evaluated
        (``auto_by_target``: chosen Q, its RMSE, the best RMSE of ``qs`` on the same epochs).
    criterion : {"mse", "variance"}
        Criterion of the ``auto`` method (:func:`energy_model.noise.auto_queue_size`,
        reference ``"centre"``, since the estimates are scored at their effective time);
        ``auto_variance`` is always the variance criterion at ``target_velocity_variance``.
    speed_noise_correction : bool
        Remove the upward bias of the speed norm of every queue estimate (and the two-point
        difference) with :func:`energy_model.gnss.ground_speed` ``sigma_v`` = the predicted
        velocity std of that queue (``noise.velocity_variance(Q)`` of the automatic
        choice's noise estimate); False: the plain norm.

    Returns
    -------
    dict
        ``{"<drive>/<phone>": {"methods": {name: {"rmse_mps", "bias_mps", "n",
        "rmse_moving_mps", ...}}, "best_q", "best_rmse_mps", "auto_q",
        "auto_rmse_ratio_to_best", "auto_within_10pct_of_best", "best_savgol", "noise",
        "auto_by_target", "n_fixes", "n_gaps", "n_scored", ...}}`` (module docstring for
        the method names and the alignment).
    """
    q_list = _check_qs(qs)
    if criterion not in ("mse", "variance"):
        raise ValueError(f"criterion must be 'mse' or 'variance', got {criterion!r}")
    savgol = []
    for w in savgol_windows:
        for k in savgol_orders:
            w, k = int(w), int(k)
            if w % 2 != 1 or w < 3:
                raise ValueError(f"savgol_windows must be odd integers >= 3, got {w}")
            if not 0 < k < w:
                raise ValueError(f"savgol_orders must be in 1..window-1, got {k} for window {w}")
            savgol.append((k, w))
    pairs = list_gsdc_pairs(data_dir)
    if drives is not None:
        drives = set(drives)
        pairs = [p for p in pairs if p[0] in drives]
    if phones is not None:
        phones = set(phones)
        pairs = [p for p in pairs if p[1] in phones]
    if not pairs:
        raise ValueError(
            f"no drive/phone pair in {data_dir} matches drives={drives}, phones={phones}"
        )
    out = {}
    for drive, phone, phone_path, span_path in pairs:
        res = _study_pair(
            phone_path,
            span_path,
            q_list,
            savgol,
            float(target_velocity_variance),
            int(noise_window),
            [float(x) for x in target_grid],
            criterion,
            bool(speed_noise_correction),
        )
        out[f"{drive}/{phone}"] = {"drive": drive, "phone": phone, **res}
    return out


def _cross_drive_targets(study: dict) -> dict:
    """Held-out choice of the automatic target: for each drive, the grid target with the
    least mean RMSE ratio to the best Q over the *other* drives' phones, applied to it."""
    out = {}
    for key, r in study.items():
        train = [v for v in study.values() if v["drive"] != r["drive"]]
        if not train:
            out[key] = None
            continue
        targets = [e["target_velocity_variance"] for e in r["auto_by_target"]]
        mean_ratio = [
            float(np.mean([v["auto_by_target"][i]["rmse_ratio_to_best"] for v in train]))
            for i in range(len(targets))
        ]
        i = int(np.argmin(mean_ratio))
        entry = r["auto_by_target"][i]
        out[key] = {
            "trained_on": sorted({v["drive"] for v in train}),
            "target_velocity_variance": targets[i],
            "training_mean_ratio": mean_ratio[i],
            "q": entry["q"],
            "rmse_mps": entry["rmse_mps"],
            "best_rmse_mps": entry["best_rmse_mps"],
            "rmse_ratio_to_best": entry["rmse_ratio_to_best"],
            "within_10pct_of_best": bool(entry["rmse_ratio_to_best"] <= 1.10),
        }
    return out


def run_gsdc_check(data_dir, **kwargs) -> dict:
    """The GSDC check as one JSON-ready summary (``evplan validate gsdc --json``).

    Runs :func:`speed_error_study` (by default with ``qs = 1..20``, so that the best queue
    lies inside the range for every phone) and adds the held-out ("cross-drive") automatic
    choice: the target of :func:`energy_model.noise.auto_queue_size` is picked from
    ``TARGET_GRID`` on the other drive's phones (least mean RMSE ratio to their best Q) and
    scored on this drive, so no drive is scored with a target fitted on it. The check's
    automatic choice ``auto_choice`` is the reference-speed (RMC) choice where the log has a
    receiver speed, else the noise-only choice (module docstring, 7).

    Parameters
    ----------
    data_dir : str or os.PathLike
        The ``gsdc`` folder.
    **kwargs
        Passed to :func:`speed_error_study`.

    Returns
    -------
    dict
        ``{"pairs": N, "qs": [...], "results": {"<drive>/<phone>": {"best_q",
        "best_q_at_edge", "best_rmse_mps", "two_point_rmse_mps", "auto_q", "auto_rmse_mps",
        "auto_rmse_ratio_to_best", "auto_within_10pct_of_best", "auto_cross_drive": {...},
        "auto_doppler_q", "auto_doppler_rmse_ratio_to_best", "auto_doppler_within_10pct_of_best",
        "auto_choice": {"source", "q", "rmse_mps", "rmse_ratio_to_best",
        "within_10pct_of_best"}, "best_savgol", "best_savgol_rmse_mps", "phone_rmc_rmse_mps",
        "n_scored", "methods": {name: {"rmse_mps", "bias_mps", "n"}}}}, "summary": {"pairs",
        "auto_choice": {"pairs", "within_10pct_of_best", "mean_ratio_to_best",
        "max_ratio_to_best", "sources"}, "auto_reference_speed": {...}, "auto_noise_only":
        {...}, "auto_within_10pct_of_best", "auto_doppler_within_10pct_of_best", ...},
        "study": <the full speed_error_study dict>}``; only str, int, float, bool, None.
    """
    kwargs.setdefault("qs", range(1, 21))
    study = speed_error_study(data_dir, **kwargs)
    qs = _check_qs(kwargs["qs"])
    cross = _cross_drive_targets(study)
    results = {}
    for key, r in study.items():
        m = r["methods"]
        results[key] = {
            "best_q": r["best_q"],
            "best_q_at_edge": bool(r["best_q"] in (qs[0], qs[-1]) and len(qs) > 1),
            "best_rmse_mps": r["best_rmse_mps"],
            "two_point_rmse_mps": m["two_point"]["rmse_mps"],
            "auto_q": r["auto_q"],
            "auto_rmse_mps": m["auto"]["rmse_mps"],
            "auto_rmse_ratio_to_best": r["auto_rmse_ratio_to_best"],
            "auto_within_10pct_of_best": r["auto_within_10pct_of_best"],
            "auto_cross_drive": cross[key],
            "auto_doppler_q": r["auto_doppler_q"],
            "auto_doppler_rmse_ratio_to_best": r["auto_doppler_rmse_ratio_to_best"],
            "auto_doppler_within_10pct_of_best": r["auto_doppler_within_10pct_of_best"],
            "auto_choice": {
                "source": r["auto_choice_source"],
                "q": r["auto_choice_q"],
                "rmse_mps": r["auto_choice_rmse_mps"],
                "rmse_ratio_to_best": r["auto_choice_rmse_ratio_to_best"],
                "within_10pct_of_best": r["auto_choice_within_10pct_of_best"],
            },
            "best_savgol": r["best_savgol"],
            "best_savgol_rmse_mps": m[r["best_savgol"]]["rmse_mps"] if r["best_savgol"] else None,
            "phone_rmc_rmse_mps": m.get("phone_rmc_speed", {}).get("rmse_mps"),
            "n_scored": r["n_scored"],
            "methods": {
                k: {"rmse_mps": v["rmse_mps"], "bias_mps": v["bias_mps"], "n": v["n"]}
                for k, v in m.items()
            },
        }
    n = len(results)

    def ratios(get):
        vals = [get(r) for r in results.values()]
        vals = [v for v in vals if v is not None]
        return {
            "pairs": len(vals),
            "within_10pct_of_best": sum(v <= 1.10 for v in vals),
            "mean_ratio_to_best": float(np.mean(vals)) if vals else None,
            "max_ratio_to_best": float(np.max(vals)) if vals else None,
        }

    summary = {
        "pairs": n,
        # the check's automatic choice: reference-speed (RMC) choice where the log carries a
        # receiver speed, else the noise-only choice; then each of the two on its own
        "auto_choice": {
            **ratios(lambda r: r["auto_choice"]["rmse_ratio_to_best"]),
            "sources": {
                src: sum(r["auto_choice"]["source"] == src for r in results.values())
                for src in sorted({r["auto_choice"]["source"] for r in results.values()})
            },
        },
        "auto_reference_speed": ratios(lambda r: r["auto_doppler_rmse_ratio_to_best"]),
        "auto_noise_only": ratios(lambda r: r["auto_rmse_ratio_to_best"]),
        "proposed_best_beats_two_point": sum(
            r["best_rmse_mps"] < r["two_point_rmse_mps"] for r in results.values()
        ),
        "auto_beats_two_point": sum(
            r["auto_rmse_mps"] < r["two_point_rmse_mps"] for r in results.values()
        ),
        "auto_within_10pct_of_best": sum(r["auto_within_10pct_of_best"] for r in results.values()),
        "auto_cross_drive_within_10pct_of_best": sum(
            bool(r["auto_cross_drive"] and r["auto_cross_drive"]["within_10pct_of_best"])
            for r in results.values()
        ),
        "auto_doppler_within_10pct_of_best": sum(
            bool(r["auto_doppler_within_10pct_of_best"]) for r in results.values()
        ),
        "auto_cross_drive_available": sum(
            r["auto_cross_drive"] is not None for r in results.values()
        ),
    }
    return {"pairs": n, "qs": qs, "results": results, "summary": summary, "study": study}
