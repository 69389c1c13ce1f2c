"""GSDC check: speed error of the estimators against the SPAN reference.

Independent anchors: the data README's table "Phone fixes against the SPAN reference" (speed
from consecutive fixes: bias and s.d. per phone), a synthetic drive with known motion, and the
identity of the proposed estimator with a centred Savitzky-Golay filter of order 2.
"""

from __future__ import annotations

import json
from datetime import datetime, timedelta, timezone

import numpy as np
import pytest
from numpy.testing import assert_allclose

from energy_model.noise import reference_queue_size
from energy_model.studies.gsdc import list_gsdc_pairs, run_gsdc_check, speed_error_study

MTV1 = "2020-05-14-US-MTV-1"
# README: speed from positions, bias and s.d. (m/s), per drive/phone
README_TWO_POINT = {
    f"{MTV1}/Pixel4": (0.008, 0.50),
    f"{MTV1}/Pixel4XLModded": (0.015, 0.26),
    "2020-06-05-US-MTV-2/Pixel4": (0.013, 0.56),
    "2020-06-05-US-MTV-2/Pixel4XL": (0.021, 2.09),
}


@pytest.fixture(scope="module")
def one_drive(gsdc_dir):
    study = speed_error_study(gsdc_dir, drives=[MTV1], phones=["Pixel4"])
    assert list(study) == [f"{MTV1}/Pixel4"]
    return study[f"{MTV1}/Pixel4"]


def test_one_drive_two_point_matches_readme(one_drive):
    m = one_drive["methods"]["two_point"]
    bias, sd = README_TWO_POINT[f"{MTV1}/Pixel4"]
    assert abs(m["bias_mps"] - bias) < 0.02
    assert_allclose(m["rmse_mps"], np.hypot(sd, bias), rtol=0.05)
    assert one_drive["n_gaps"] == 2  # the README's two 2 s gaps
    assert one_drive["n_scored"] > 1500


def test_one_drive_proposed_beats_two_point(one_drive):
    m = one_drive["methods"]
    two = m["two_point"]["rmse_mps"]
    best_q = one_drive["best_q"]
    assert 2 <= best_q <= 9  # an interior optimum: noise against lag
    assert m[f"proposed_q{best_q}"]["rmse_mps"] < 0.5 * two
    assert abs(m[f"proposed_q{best_q}"]["bias_mps"]) < 0.05
    # at the automatically chosen Q (Doppler-referenced) it beats the two-point difference by
    # far; the noise-based choice (noise.auto_queue_size defaults) is never worse than it
    assert m["auto_doppler"]["rmse_mps"] < 0.5 * two
    assert m["auto"]["q"] == one_drive["auto_q"] >= 1
    assert m["auto"]["rmse_mps"] <= two * (1 + 1e-12)
    # Q = 1 is the two-point difference
    assert m["proposed_q1"]["rmse_mps"] == pytest.approx(two, rel=1e-12)


def test_one_drive_doppler_auto_q_lands_near_best(one_drive, gsdc_dir):
    """The automatic Q referenced to the phone's own Doppler speed: within 10 % of the best
    Q's RMSE; and it is computed from the phone log alone (recomputed here without the
    reference, on a simpler epoch set: all full-queue epochs of the gap-free segments, by
    ``reference_queue_size`` and, on this phone the same, by plain linear interpolation of
    the Doppler speed at the queue centre)."""
    m = one_drive["methods"]
    best = one_drive["best_rmse_mps"]
    q = one_drive["auto_doppler_q"]
    assert m["auto_doppler"]["q"] == q
    assert m["auto_doppler"]["rmse_mps"] <= 1.10 * best
    assert one_drive["auto_doppler_within_10pct_of_best"]

    from energy_model.gnss import geodetic_to_enu
    from energy_model.io.nmea import read_nmea
    from energy_model.velocity import velocity_series

    phone = read_nmea(gsdc_dir / MTV1 / "Pixel4_chipset.nmea.gz")
    e, n, _ = geodetic_to_enu(phone.lat_deg, phone.lon_deg)
    pos = np.column_stack([e, n])
    cuts = np.flatnonzero(np.diff(phone.time_s) > 1.5) + 1
    gaps = {}
    for Q in range(1, 11):
        diffs = []
        for seg in np.split(np.arange(len(phone)), cuts):
            v = velocity_series(pos[seg], 1.0, Q)[Q:]
            t_eff = phone.time_s[seg][Q:] - Q / 2.0
            rmc = np.interp(t_eff, phone.time_s, phone.channels["speed_mps"])
            diffs.append(np.hypot(v[:, 0], v[:, 1]) - rmc)
        gaps[Q] = np.sqrt(np.mean(np.concatenate(diffs) ** 2))
    assert min(gaps, key=gaps.get) == q
    q_lib, rms = reference_queue_size(
        pos, 1.0, phone.channels["speed_mps"], qs=range(1, 11), time_s=phone.time_s
    )
    assert q_lib == q
    assert rms[q] == pytest.approx(gaps[q], rel=0.1)


def test_one_drive_alignment(one_drive):
    m = one_drive["methods"]
    for Q in range(3, 11):
        e = m[f"proposed_q{Q}"]
        # compared at the newest sample the lag of Q/2 samples dominates the error
        assert e["rmse_at_newest_mps"] > 1.5 * e["rmse_mps"]
        assert e["lag_s"] == Q / 2.0
    # a centred order-2 Savitzky-Golay filter of window Q+1 is the same estimator: equal
    # errors when each is compared at the time it refers to (epochs differ by Q/2 samples)
    for Q in (4, 6, 8, 10):
        assert_allclose(
            m[f"savgol_p2_w{Q + 1}"]["rmse_mps"], m[f"proposed_q{Q}"]["rmse_mps"], rtol=0.02
        )


@pytest.fixture(scope="module")
def full_check(gsdc_dir):
    return run_gsdc_check(gsdc_dir)


def test_full_check_all_phones(full_check):
    """All four phones: the proposed estimator at its best Q and at the automatic Q beats the
    two-point difference; the two-point error agrees with the README's independent table.

    The Doppler-referenced automatic Q lands within 10 % of the best RMSE on every phone.
    Whether the noise-based automatic Q (auto_queue_size) does is reported per phone, for the
    noise module's defaults and for a target picked on the other drive; on these drives it
    does not in general, so it is checked for consistency here, not asserted.
    """
    check = full_check
    json.dumps(check)  # JSON-ready
    assert check["pairs"] == 4 and check["qs"] == list(range(1, 21))
    for key, r in check["results"].items():
        m = r["methods"]
        assert not r["best_q_at_edge"], key
        assert r["best_rmse_mps"] == min(m[f"proposed_q{q}"]["rmse_mps"] for q in check["qs"])
        assert r["best_rmse_mps"] < 0.75 * r["two_point_rmse_mps"], key
        assert r["auto_rmse_mps"] <= r["two_point_rmse_mps"] * (1 + 1e-12), key
        assert m["auto_doppler"]["rmse_mps"] < 0.75 * r["two_point_rmse_mps"], key
        bias, sd = README_TWO_POINT[key]
        assert_allclose(r["two_point_rmse_mps"], np.hypot(sd, bias), rtol=0.05)
        assert abs(m["two_point"]["bias_mps"] - bias) < 0.02
        ratio = r["auto_rmse_mps"] / r["best_rmse_mps"]
        assert r["auto_rmse_ratio_to_best"] == pytest.approx(ratio)
        assert r["auto_within_10pct_of_best"] == (ratio <= 1.10)
        assert r["auto_doppler_within_10pct_of_best"], key
        cross = r["auto_cross_drive"]
        assert key.split("/")[0] not in cross["trained_on"]
        assert cross["within_10pct_of_best"] == (cross["rmse_ratio_to_best"] <= 1.10)
        # the check's automatic choice: every phone log carries an RMC speed, so it is the
        # reference-speed (Doppler) choice; the noise-only choice is reported beside it
        choice = r["auto_choice"]
        assert choice["source"] == "reference_speed", key
        assert (
            choice["q"]
            == r["auto_doppler_q"]
            == check["study"][key]["methods"]["auto_doppler"]["q"]
        )
        assert choice["rmse_ratio_to_best"] == pytest.approx(r["auto_doppler_rmse_ratio_to_best"])
        assert choice["rmse_ratio_to_best"] <= 1.08, key
    s = check["summary"]
    assert s["proposed_best_beats_two_point"] == 4
    assert s["auto_doppler_within_10pct_of_best"] == 4
    assert s["auto_choice"]["within_10pct_of_best"] == 4
    assert s["auto_choice"]["sources"] == {"reference_speed": 4}
    assert s["auto_choice"]["mean_ratio_to_best"] < 1.03
    assert s["auto_reference_speed"] == {k: s["auto_choice"][k] for k in s["auto_reference_speed"]}
    noise_only = [r["auto_rmse_ratio_to_best"] for r in check["results"].values()]
    assert s["auto_noise_only"]["mean_ratio_to_best"] == pytest.approx(np.mean(noise_only))
    assert s["auto_noise_only"]["within_10pct_of_best"] == s["auto_within_10pct_of_best"]
    # on three of the four phones the reference-speed choice is the best Q itself
    exact = [k for k, r in check["results"].items() if r["auto_choice"]["q"] == r["best_q"]]
    assert len(exact) >= 3, exact


# The least-predicted-MSE criterion was designed on this phone (and on simulated tracks);
# the other three are held out.
DESIGN_PHONE = f"{MTV1}/Pixel4"


def test_mse_auto_q_on_held_out_phones(full_check):
    """The automatic Q (``criterion="mse"``, the study's default) against the best Q of 1..20.

    Reached, without any tuning on these phones: within 10 % of the best RMSE on two of the
    three held-out phones (MTV-1 Pixel 4 XL Modded, MTV-2 Pixel 4 XL) and within 20 % on the
    third (MTV-2 Pixel 4); on the design phone itself it is 66 % worse than the best (its
    1 Hz phone error is correlated over about a second, which the white + random-walk noise
    model reads as a random walk and so over-predicts the noise of long queues). The mean
    ratio over the held-out phones is well below the variance criterion's (default target).
    """
    res = full_check["results"]
    study = full_check["study"]
    held_out = [k for k in res if k != DESIGN_PHONE]
    assert len(held_out) == 3
    for key in res:
        assert study[key]["auto_criterion"] == "mse"
        assert study[key]["methods"]["auto"]["criterion"] == "mse"
    ratios = {k: res[k]["auto_rmse_ratio_to_best"] for k in held_out}
    within = [k for k in held_out if ratios[k] <= 1.10]
    assert set(within) == {f"{MTV1}/Pixel4XLModded", "2020-06-05-US-MTV-2/Pixel4XL"}, ratios
    assert max(ratios.values()) < 1.20, ratios
    var_ratios = [study[k]["auto_variance_rmse_ratio_to_best"] for k in held_out]
    assert np.mean(list(ratios.values())) < np.mean(var_ratios) - 0.15
    # the variance criterion is still the one reported as auto_variance, unchanged
    for key in res:
        q_var = study[key]["auto_variance_q"]
        assert study[key]["methods"]["auto_variance"]["q"] == q_var
        assert study[key]["methods"]["auto_variance"]["rmse_mps"] == pytest.approx(
            study[key]["methods"][f"proposed_q{q_var}"]["rmse_mps"]
        )


def test_speed_noise_correction_removes_the_norm_bias(gsdc_dir, one_drive):
    """``ground_speed`` with the predicted velocity std: the two-point speed's upward bias
    (the norm of a noisy vector) shrinks; the RMSE changes by under 2 %."""
    corr = speed_error_study(
        gsdc_dir, drives=[MTV1], phones=["Pixel4"], speed_noise_correction=True, target_grid=()
    )[f"{MTV1}/Pixel4"]
    assert corr["speed_noise_correction"] and not one_drive["speed_noise_correction"]
    before = one_drive["methods"]["two_point"]
    after = corr["methods"]["two_point"]
    assert before["bias_mps"] > 0
    assert abs(after["bias_mps"]) < abs(before["bias_mps"])
    assert_allclose(after["rmse_mps"], before["rmse_mps"], rtol=0.02)
    q = one_drive["best_q"]
    assert_allclose(
        corr["methods"][f"proposed_q{q}"]["rmse_mps"],
        one_drive["methods"][f"proposed_q{q}"]["rmse_mps"],
        rtol=0.02,
    )


# ----------------------------------------------------------------------- synthetic drive


def _sentence(body: str) -> str:
    c = 0
    for ch in body:
        c ^= ord(ch)
    return f"${body}*{c:02X}"


def _coord(value: float, deg_digits: int, pos: str, neg: str) -> str:
    a = abs(value)
    d = int(a)
    return f"{d:0{deg_digits}d}{(a - d) * 60.0:010.7f},{pos if value >= 0 else neg}"


def _write_log(path, times, lat, lon, speed_mps=None):
    """GGA + RMC log; the RMC speed field is 0.0 when ``speed_mps`` is None, or empty
    (no speed channel) when ``speed_mps == "empty"``."""
    day = datetime(2021, 6, 1, tzinfo=timezone.utc)
    lines = []
    if speed_mps is None:
        speed_mps = np.zeros(len(times))
    for k, (t, la, lo) in enumerate(zip(times, lat, lon, strict=True)):
        stamp = day + timedelta(seconds=float(t))
        hms = stamp.strftime("%H%M%S") + f".{round(stamp.microsecond / 1e4):02d}"
        pos = f"{_coord(la, 2, 'N', 'S')},{_coord(lo, 3, 'E', 'W')}"
        lines.append(_sentence(f"GPGGA,{hms},{pos},1,10,0.9,10.0,M,-30.0,M,,"))
        sog = "" if isinstance(speed_mps, str) else f"{speed_mps[k] / 0.514444:.3f}"
        lines.append(_sentence(f"GPRMC,{hms},A,{pos},{sog},0.0,{stamp:%d%m%y},,,A"))
    path.write_text("\n".join(lines) + "\n")


def _drive(t):
    """Accelerating and turning: speed 5 + 0.02 t (m/s) on a circle of radius 4 km."""
    s = 5.0 * t + 0.01 * t * t
    ang = s / 4000.0
    east, north = 4000.0 * np.sin(ang), 4000.0 * (1.0 - np.cos(ang))
    lat = 37.0 + north / 111_000.0
    lon = -122.0 + east / (111_000.0 * np.cos(np.radians(37.0)))
    return lat, lon, 5.0 + 0.02 * t


def test_synthetic_drive_alignment_and_gaps(tmp_path):
    rng = np.random.default_rng(3)
    drive = tmp_path / "gsdc" / "2021-06-01-SYN"
    drive.mkdir(parents=True)
    t_ref = 36000.0 + np.arange(0, 700.0, 0.1)
    lat, lon, _ = _drive(t_ref - 36000.0)
    _write_log(drive / "SPAN_Phone_10Hz.nmea", t_ref, lat, lon)
    t_ph = 36005.0 + np.arange(600.0)
    t_ph = np.delete(t_ph, [200, 401])  # two 2 s gaps, as in the Pixel 4 logs
    lat, lon, _ = _drive(t_ph - 36000.0)
    noise_m = 0.3
    lat = lat + rng.normal(0, noise_m, lat.size) / 111_000.0
    lon = lon + rng.normal(0, noise_m, lon.size) / (111_000.0 * np.cos(np.radians(37.0)))
    _write_log(drive / "Phone_chipset.nmea", t_ph, lat, lon)

    pairs = list_gsdc_pairs(tmp_path / "gsdc")
    assert [(p[0], p[1]) for p in pairs] == [("2021-06-01-SYN", "Phone")]
    r = speed_error_study(tmp_path / "gsdc", qs=range(1, 9))["2021-06-01-SYN/Phone"]
    assert r["n_gaps"] == 2
    m = r["methods"]
    # i.i.d. noise of 0.3 m per axis: the two-point speed error is about 0.3*sqrt(2) m/s
    assert_allclose(m["two_point"]["rmse_mps"], noise_m * np.sqrt(2), rtol=0.15)
    # at the effective time the remaining error is the noise, which falls as Q grows
    # (sd of the LS slope: sigma * sqrt(12 / (Q (Q+1) (Q+2))))
    for Q in (4, 8):
        expected = noise_m * np.sqrt(12.0 / (Q * (Q + 1) * (Q + 2)))
        assert_allclose(m[f"proposed_q{Q}"]["rmse_mps"], expected, rtol=0.2)
        # at the newest sample the lag adds 0.02 m/s^2 * Q/2 s of speed error
        assert m[f"proposed_q{Q}"]["rmse_at_newest_mps"] > m[f"proposed_q{Q}"]["rmse_mps"]
        assert_allclose(m[f"proposed_q{Q}"]["bias_mps"], 0.0, atol=0.02)
        assert_allclose(
            m[f"proposed_q{Q}"]["rmse_at_newest_mps"] ** 2 - m[f"proposed_q{Q}"]["rmse_mps"] ** 2,
            (0.02 * Q / 2) ** 2,
            rtol=0.5,
            atol=2e-3,
        )


def _synthetic_study(tmp_path, rmc, rng):
    drive = tmp_path / "gsdc" / "2021-06-01-SYN"
    drive.mkdir(parents=True)
    t_ref = 36000.0 + np.arange(0, 700.0, 0.1)
    lat, lon, _ = _drive(t_ref - 36000.0)
    _write_log(drive / "SPAN_Phone_10Hz.nmea", t_ref, lat, lon)
    t_ph = 36005.0 + np.arange(600.0)
    lat, lon, speed = _drive(t_ph - 36000.0)
    lat = lat + rng.normal(0, 0.3, lat.size) / 111_000.0
    lon = lon + rng.normal(0, 0.3, lon.size) / (111_000.0 * np.cos(np.radians(37.0)))
    sog = "empty" if rmc == "empty" else speed + rng.normal(0.0, 0.1, speed.size)
    _write_log(drive / "Phone_chipset.nmea", t_ph, lat, lon, sog)
    return speed_error_study(tmp_path / "gsdc", qs=range(1, 9), target_grid=())[
        "2021-06-01-SYN/Phone"
    ]


@pytest.mark.parametrize("rmc", ["doppler", "empty"])
def test_automatic_choice_falls_back_to_noise_only(tmp_path, rmc):
    """With a receiver speed in the log the check's automatic choice is the reference-speed
    one; without (empty RMC speed fields) it is the noise-only MSE choice."""
    r = _synthetic_study(tmp_path, rmc, np.random.default_rng(5))
    m = r["methods"]
    if rmc == "empty":
        assert "phone_rmc_speed" not in m and "auto_doppler" not in m
        assert r["auto_doppler_q"] is None and r["auto_doppler_rms_by_q"] is None
        assert r["auto_choice_source"] == "noise_mse"
        assert r["auto_choice_q"] == r["auto_q"]
        assert r["auto_choice_rmse_ratio_to_best"] == pytest.approx(r["auto_rmse_ratio_to_best"])
    else:
        assert r["auto_choice_source"] == "reference_speed"
        assert r["auto_choice_q"] == r["auto_doppler_q"] == m["auto_doppler"]["q"]
        rms = r["auto_doppler_rms_by_q"]
        assert set(rms) == {str(q) for q in range(1, 9)}
        assert min(rms, key=rms.get) == str(r["auto_doppler_q"])
        # steady acceleration, white noise: the longest queue is best; the choice is near it
        assert r["auto_choice_rmse_ratio_to_best"] <= 1.05


def test_bad_input(tmp_path, gsdc_dir):
    with pytest.raises(ValueError, match="not a directory"):
        list_gsdc_pairs(tmp_path / "missing")
    with pytest.raises(ValueError, match="no '<phone>_chipset.nmea'"):
        list_gsdc_pairs(tmp_path)
    with pytest.raises(ValueError, match="qs must be"):
        speed_error_study(gsdc_dir, qs=[0, 1])
    with pytest.raises(ValueError, match="savgol_windows must be odd"):
        speed_error_study(gsdc_dir, savgol_windows=(6,))
    with pytest.raises(ValueError, match="no drive/phone pair"):
        speed_error_study(gsdc_dir, phones=["Nokia3310"])
    with pytest.raises(ValueError, match="criterion"):
        speed_error_study(gsdc_dir, criterion="oracle")
