"""Cross-validation on a small MOTIVES subset: shape, fold discipline, recomputed figures."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from energy_model.studies.validation import MAIN_METHODS, fold_assignment, validate_motives

IDS = ("001", "016", "050", "074")
SMALL = {
    "q_candidates": (2, None),
    "qa_candidates": (4, 6),
    "glitch_candidates": (None, 1.0),
    "compare_sources": False,
}


@pytest.fixture(scope="module")
def result(motives_dir):
    return validate_motives(motives_dir, folds=2, seed=0, trip_ids=IDS, **SMALL)


def test_shape(result):
    assert result["trips"] == 4 and result["folds"] == 2
    assert set(MAIN_METHODS) <= set(result["methods"])
    for summary in result["methods"].values():
        for key in ("median_accuracy_pct", "mean_accuracy_pct", "worst_accuracy_pct"):
            assert np.isfinite(summary[key])
        assert summary["worst_accuracy_pct"] <= summary["median_accuracy_pct"] <= 100.0
    assert len(result["per_trip"]) == 4


def test_every_trip_scored_once_with_parameters_from_other_folds(result, motives_dir):
    from energy_model.calibration import calibrate
    from energy_model.io.motives import list_motives_trips, read_motives_trip
    from energy_model.trip_energy import estimate_trip_energy
    from energy_model.vehicle import Vehicle, parse_vehicle

    scored = [t for f in result["fold_settings"] for t in f["test_trips"]]
    assert sorted(scored) == sorted(IDS)
    files = list_motives_trips(motives_dir)
    fold = result["fold_settings"][0]
    train = [t for t in IDS if t not in fold["test_trips"]]
    # The fold's vehicle is exactly the calibration on the other fold's trips.
    veh = calibrate([read_motives_trip(files[t]) for t in train]).vehicle
    stored = parse_vehicle(fold["vehicle"])
    assert isinstance(veh, Vehicle) and stored.Kt.keys() == veh.Kt.keys() == {"road"}
    for name in ("Km", "Kv", "drivetrain_efficiency", "auxiliary_power_w"):
        assert_allclose(getattr(stored, name), getattr(veh, name), rtol=1e-9)
    assert_allclose(stored.kt("road"), veh.kt("road"), rtol=1e-9)
    rows = {r["trip"]: r for r in result["per_trip"]}
    for t in fold["test_trips"]:
        trace = read_motives_trip(files[t])
        can = estimate_trip_energy(trace, veh, method="can_speed").energy_wh
        assert_allclose(rows[t]["predicted_wh"]["can_speed"], can, rtol=1e-9)


def test_truth_accuracy_and_baseline_recomputed(result, motives_dir):
    from energy_model.io.motives import read_motives_manifest

    manifest = read_motives_manifest(motives_dir)
    rows = {r["trip"]: r for r in result["per_trip"]}
    for t, r in rows.items():
        assert_allclose(r["measured_wh"], manifest[t]["energy_wh_vi"], atol=0.06)
        for m, p in r["predicted_wh"].items():
            acc = (1 - abs(p - r["measured_wh"]) / r["measured_wh"]) * 100
            assert_allclose(r["accuracy_pct"][m], acc, rtol=1e-12)
    # wh_per_km: the training trips' energy per GNSS metre times the trip's GNSS distance.
    for fold in result["fold_settings"]:
        train = [t for t in IDS if t not in fold["test_trips"]]
        per_m = sum(rows[t]["measured_wh"] for t in train) / sum(
            rows[t]["gnss_distance_m"] for t in train
        )
        for t in fold["test_trips"]:
            assert_allclose(
                rows[t]["predicted_wh"]["wh_per_km"], per_m * rows[t]["gnss_distance_m"]
            )
    med = np.median([r["accuracy_pct"]["gnss_proposed"] for r in rows.values()])
    assert_allclose(result["methods"]["gnss_proposed"]["median_accuracy_pct"], med)
    # Sane accuracy even on this tiny training set.
    assert result["methods"]["can_speed"]["worst_accuracy_pct"] > 80.0
    assert result["methods"]["gnss_proposed"]["worst_accuracy_pct"] > 80.0


def test_folds_seeded_and_errors(motives_dir):
    a = fold_assignment(20, 5, seed=3)
    assert_allclose(a, fold_assignment(20, 5, seed=3))
    assert np.bincount(a).tolist() == [4] * 5
    assert not np.array_equal(a, fold_assignment(20, 5, seed=4))
    with pytest.raises(ValueError, match="folds"):
        validate_motives(motives_dir, folds=1, trip_ids=IDS, **SMALL)
    with pytest.raises(ValueError, match="at least 5 trips"):
        validate_motives(motives_dir, folds=5, trip_ids=IDS, **SMALL)
    with pytest.raises(ValueError, match="trip_ids"):
        validate_motives(motives_dir, folds=2, trip_ids=("001", "999"), **SMALL)


def test_plot(result, tmp_path):
    from energy_model.studies.validation import plot_validation

    out = tmp_path / "v.png"
    plot_validation(result, out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_speed_scale_recomputed_from_training_distances(result, motives_dir):
    """The fold's speed scale is sum CAN distance / sum GNSS distance over its training trips,
    and a prediction made with it equals the pipeline run on rescaled kinematics."""
    import dataclasses

    from energy_model.io.motives import list_motives_trips, read_motives_trip
    from energy_model.kinematics import gnss_kinematics
    from energy_model.studies.validation import GNSS_LAG_S
    from energy_model.trip_energy import energy_from_kinematics, sample_intervals
    from energy_model.vehicle import parse_vehicle

    files = list_motives_trips(motives_dir)
    rows = {r["trip"]: r for r in result["per_trip"]}
    for fold in result["fold_settings"]:
        train = [t for t in IDS if t not in fold["test_trips"]]
        can = 0.0
        for t in train:
            tr = read_motives_trip(files[t])
            can += float(np.dot(tr.channels["speed_mps"], sample_intervals(tr.time_s)))
        gnss = sum(rows[t]["gnss_distance_m"] for t in train)
        assert_allclose(fold["speed_scale"], can / gnss, rtol=1e-12)
        assert 0.95 < fold["speed_scale"] < 1.0  # GNSS tracks are longer than CAN distance
        setting = fold["gnss_proposed"]
        scale = fold["speed_scale"] if setting["speed_scale"] else 1.0
        qa = setting["acceleration_Q"]
        if not isinstance(qa, int):
            qa = tuple((float("inf") if u is None else u, k) for u, k in qa)
        vehicle = parse_vehicle(fold["vehicle"])
        for t in fold["test_trips"]:
            g = setting["glitch_threshold"]
            kin = gnss_kinematics(
                read_motives_trip(files[t]),
                Q=None if setting["Q"] == "auto" else setting["Q"],
                acceleration_Q=qa,
                gnss_lag_s=GNSS_LAG_S,
                repair_glitches=g is not None,
                glitch_threshold=3.0 if g is None else g,
            )
            kin = dataclasses.replace(
                kin,
                speed_mps=kin.speed_mps * scale,
                acceleration_mps2=kin.acceleration_mps2 * scale,
                distance_m=kin.distance_m * scale,
            )
            est = energy_from_kinematics(kin, vehicle, "proposed").energy_wh
            assert_allclose(rows[t]["predicted_wh"]["gnss_proposed"], est, rtol=1e-9)


def test_speed_scale_candidates_checked(motives_dir):
    with pytest.raises(ValueError, match="speed_scale_candidates"):
        validate_motives(
            motives_dir, folds=2, trip_ids=IDS, **{**SMALL, "speed_scale_candidates": (0.98,)}
        )
    with pytest.raises(ValueError, match="speed_scale_candidates"):
        validate_motives(
            motives_dir, folds=2, trip_ids=IDS, **{**SMALL, "speed_scale_candidates": ()}
        )
