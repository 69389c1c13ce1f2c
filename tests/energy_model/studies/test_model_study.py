"""Model-variant study: the baseline reproduces the library calibration; variants reduce."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from energy_model.power import battery_power
from energy_model.studies.model_study import VARIANTS, run_model_study, variant_power
from energy_model.vehicle import Vehicle

IDS = (
    "001", "002", "005", "010", "016", "020", "026", "030", "040", "045", "050", "055",
    "060", "066", "074", "080", "090", "106",
)  # fmt: skip
BASE = np.array([5e-4, 0.4, 210.0, 0.95, 0.9, 590.0])


def _motion(n=200, seed=0):
    rng = np.random.default_rng(seed)
    v = np.abs(8 + 6 * np.sin(np.linspace(0, 9, n))) + rng.uniform(0, 0.5, n)
    a = np.gradient(v)
    th = 0.02 * np.sin(np.linspace(0, 4, n))
    return v, a, th


def test_baseline_equals_extended_model():
    v, a, th = _motion()
    model = Vehicle(
        Km=BASE[0], Kv=BASE[1], Kt={"road": BASE[2]}, mass_kg=1919.0, drivetrain_efficiency=BASE[3],
        regen_efficiency=BASE[4], auxiliary_power_w=BASE[5],
    )  # fmt: skip
    assert_allclose(variant_power("baseline", BASE, v, a, th), battery_power(model, v, a, th))


@pytest.mark.parametrize(
    ("variant", "extra"),
    [
        ("regen_fade", [1e-9]),  # fade speed ~0: full regeneration above it
        ("regen_cap", [1e12]),  # cap far above any braking power
        ("aux_moving", [0.0]),
        ("ambient_hvac", [0.0, 0.0]),
    ],
)
def test_variants_reduce_to_baseline(variant, extra):
    v, a, th = _motion()
    T = np.full(v.shape, 20.0)
    p = np.r_[BASE, extra]
    assert_allclose(
        variant_power(variant, p, v, a, th, T), variant_power("baseline", BASE, v, a, th),
        rtol=1e-9, atol=1e-6,
    )  # fmt: skip


def test_variant_terms_by_hand():
    v = np.array([0.0, 1.0, 10.0])
    a = np.array([0.0, -0.5, 0.0])
    th = np.zeros(3)
    base = variant_power("baseline", BASE, v, a, th)
    # A moving-only load adds exactly where v > 0.3 m/s.
    diff = variant_power("aux_moving", np.r_[BASE, 100.0], v, a, th) - base
    assert_allclose(diff, [0.0, 100.0, 100.0])
    # Heating below 16 degC, cooling above 24 degC, nothing in between.
    T = np.array([10.0, 20.0, 30.0])
    diff = variant_power("ambient_hvac", np.r_[BASE, 50.0, 30.0], v, a, th, T) - base
    assert_allclose(diff, [300.0, 0.0, 180.0])
    # Fade at 2 m/s: the braking sample at 1 m/s recovers half of the baseline's share.
    faded = variant_power("regen_fade", np.r_[BASE, 2.0], v, a, th)
    assert base[1] < BASE[5]  # braking
    assert_allclose(faded[1] - BASE[5], 0.5 * (base[1] - BASE[5]))


def test_bad_variant_and_missing_temperature():
    v, a, th = _motion(5)
    with pytest.raises(ValueError, match="variant must be one of"):
        variant_power("magic", BASE, v, a, th)
    with pytest.raises(ValueError, match="temp_c"):
        variant_power("ambient_hvac", np.r_[BASE, 1.0, 1.0], v, a, th)


@pytest.fixture(scope="module")
def study(motives_dir):
    return run_model_study(
        motives_dir, folds=3, seed=0, trip_ids=IDS, variants=("baseline", "energy_objective")
    )


def test_study_baseline_matches_library_calibration(study, motives_dir):
    """The study's own least squares reproduces energy_model.calibration on the same folds."""
    from energy_model.calibration import calibrate
    from energy_model.io.motives import list_motives_trips, read_motives_trip
    from energy_model.kinematics import can_kinematics
    from energy_model.studies.validation import fold_assignment
    from energy_model.trip_energy import energy_from_kinematics, sample_intervals

    files = list_motives_trips(motives_dir)
    traces = [read_motives_trip(files[t]) for t in IDS]
    fold = fold_assignment(len(IDS), 3, 0)
    acc = np.zeros(len(IDS))
    for k in range(3):
        vehicle = calibrate([traces[i] for i in np.flatnonzero(fold != k)]).vehicle
        for i in np.flatnonzero(fold == k):
            est = energy_from_kinematics(can_kinematics(traces[i]), vehicle, "can_speed").energy_wh
            tr = traces[i]
            true = np.dot(tr.channels["power_w"], sample_intervals(tr.time_s)) / 3600.0
            acc[i] = 100.0 * (1.0 - abs(est / true - 1.0))
    got = study["cross_validated"]["baseline"]["can_speed"]
    assert_allclose(got["median_accuracy_pct"], np.median(acc), atol=0.05)
    assert_allclose(got["worst_accuracy_pct"], acc.min(), atol=0.05)


def test_study_shape_and_in_sample_fit(study):
    assert study["trips"] == len(IDS) and study["folds"] == 3
    for by_src in study["cross_validated"].values():
        for s in by_src.values():
            assert s["worst_accuracy_pct"] <= s["median_accuracy_pct"] <= 100.0
    # The in-sample fit minimises the squared relative energy errors over the scored trips
    # themselves, so its mean accuracy is at least the held-out one (mean |error| tracks the RMS).
    for src in ("can_speed", "gnss_proposed"):
        in_sample = study["in_sample_fit"]["energy_objective"][src]["mean_accuracy_pct"]
        held_out = study["cross_validated"]["energy_objective"][src]["mean_accuracy_pct"]
        assert in_sample >= held_out - 1e-6
    assert study["trip_offset_w"]["std"] > 0


def test_study_errors(motives_dir):
    with pytest.raises(ValueError, match="variants must be from"):
        run_model_study(motives_dir, trip_ids=IDS, variants=("nope",))
    with pytest.raises(ValueError, match="folds"):
        run_model_study(motives_dir, trip_ids=IDS[:2], folds=3)
    with pytest.raises(ValueError, match="at least 12 training trips"):
        run_model_study(motives_dir, trip_ids=IDS[:6], folds=3, variants=("energy_objective",))
    assert set(VARIANTS) >= {"baseline", "ambient_hvac"}
