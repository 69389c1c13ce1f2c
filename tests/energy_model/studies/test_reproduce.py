"""Chapter-5 reproduction: table shapes, consistency with the closed-form bias (Eq. 3.4),
figures, JSON and the ``evplan reproduce`` command."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from api.cli import main
from energy_model.statistics import power_bias
from energy_model.studies.reproduce import METHODS, TABLE_FIT_KM, run_reproduction
from energy_model.studies.simulation import GM_TAU_S, TABLE_5_1, TABLE_5_3, WHITE_STD_M
from energy_model.tractive import TractiveModel


@pytest.fixture(scope="module")
def rep(tmp_path_factory):
    out = tmp_path_factory.mktemp("repro")
    return run_reproduction(seed=0, out_dir=out), out


def test_tables_have_the_thesis_shape(rep):
    r, _ = rep
    T = r.tables
    for name in ("5.1", "5.3", "5.4", "5.5"):
        assert len(T[name]) == 6
        assert {(row["terrain"], row["speed_target_mps"]) for row in T[name]} == set(TABLE_5_1)
    for row in T["5.4"]:
        for m in METHODS:
            assert np.isfinite(row[m]["power_w"]) and np.isfinite(row[m]["accuracy_pct"])
        assert row["electrical"]["accuracy_pct"] == 100.0
    p = T["5.2"]
    assert set(p["Kt"]) == {"grass", "gravel", "asphalt"}
    for key in ("Km", "Kv", "Kt[grass]", "Kt[gravel]", "Kt[asphalt]"):
        lo, hi = p["confidence_intervals"][key]
        assert lo <= (p[key] if key in p else p["Kt"][key[3:-1]]) <= hi


def test_table_5_1_matches_the_thesis_within_sampling_error(rep):
    r, _ = rep
    for row in r.tables["5.1"]:
        th = TABLE_5_1[(row["terrain"], row["speed_target_mps"])]
        assert abs(row["power_w"][0] - th[4]) < 4 * th[5] / 3 + 0.5
        assert abs(row["speed_mps"][0] - th[0]) < 0.03
        assert abs(row["distance_m"][0] - th[2]) < 0.06 * th[2]


def test_identified_model_fits_the_trials(rep):
    r, _ = rep
    p = r.tables["5.2"]
    # trial-to-trial spread of Table 5.1 is 1.5-5.6 W: the fit cannot do much better
    assert 1.0 < p["rmse_w"] < 5.0
    if p["Km"] == TABLE_FIT_KM:
        assert "fixed" in p["fit"]
    # the reference speed through the identified model predicts the electrical power
    for row in r.tables["5.4"]:
        assert row["reference_speed"]["accuracy_pct"] > 92.0


def test_two_point_excess_power_matches_the_closed_form_bias(rep):
    """Two-point minus reference-speed power equals the bias of Eq. 3.4 for the velocity
    noise the simulator injects, var = (2 sw^2 + 2 sc^2 (1 - rho)) / dt^2 (white + Gauss-Markov
    difference over one step)."""
    r, _ = rep
    p = r.tables["5.2"]
    dt = 0.2
    for row in r.tables["5.4"]:
        key = (row["terrain"], row["speed_target_mps"])
        sw = WHITE_STD_M[key[0]]
        sc2 = TABLE_5_3[key][1] ** 2 - sw**2
        var = (2 * sw**2 + 2 * sc2 * (1 - np.exp(-dt / GM_TAU_S))) / dt**2
        model = TractiveModel(Km=p["Km"], Kv=p["Kv"], Kt=p["Kt"][key[0]])
        v = next(x for x in r.tables["5.1"] if (x["terrain"], x["speed_target_mps"]) == key)
        expected = power_bias(model, v["speed_mps"][0], np.sqrt(var))
        excess = row["gnss_two_point"]["power_w"] - row["reference_speed"]["power_w"]
        assert abs(excess - expected) < 0.2 * expected + 1.0, (key, excess, expected)


def test_proposed_and_unbiased_close_to_reference_and_better_than_baseline(rep):
    r, _ = rep
    for row in r.tables["5.4"]:
        ref = row["reference_speed"]["power_w"]
        assert abs(row["gnss_unbiased"]["power_w"] - ref) < 1.5
        assert abs(row["gnss_auto_q"]["power_w"] - ref) < 1.5
        assert abs(row["gnss_proposed"]["power_w"] - ref) < 2.5
    assert r.summary["mean_improvement_pts"] > 0.0
    for row in r.tables["5.5"]:
        assert_allclose(
            row["variation_pts"], row["proposed_accuracy_pct"] - row["baseline_accuracy_pct"]
        )


def test_queue_study_auto_beats_total_std(rep):
    q = rep[0].queue_study
    assert q["auto"]["speed_rmse_mps"] < q["total_std"]["speed_rmse_mps"]
    t = q["target_velocity_variance"]
    assert 0.5 * t < q["auto"]["noise_variance_mps2"] < 2 * t
    # the least-MSE criterion (no target) also beats the total-std queue, and nothing beats
    # the oracle Q; the variance and MSE choices both land near it
    assert q["auto_mse"]["speed_rmse_mps"] < 0.75 * q["total_std"]["speed_rmse_mps"]
    best = q["best"]["speed_rmse_mps"]
    for name in ("auto", "auto_mse", "total_std"):
        assert q[name]["speed_rmse_mps"] >= best
    assert q["auto_mse"]["speed_rmse_mps"] < 1.25 * best


def test_fit_note_is_honest(rep):
    """The full fit either succeeds or the note says why it failed and what was fixed."""
    note = rep[0].tables["5.2"]["fit"]
    if rep[0].tables["5.2"]["Km"] == TABLE_FIT_KM:
        assert "full fit failed" in note and "not identifiable" in note
    else:
        assert note.startswith("Km, Kv, Kt per terrain fitted")


def test_figures_and_json_written(rep):
    r, out = rep
    for key in ("fig_5_6", "fig_5_8"):
        path = r.figures[key]
        data = path.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n"
        assert len(data) > 20_000  # a real plot, not an empty canvas
    import matplotlib.image as mpimg

    img = mpimg.imread(r.figures["fig_5_8"])
    assert img.shape[0] > 300 and img.shape[1] > 600
    assert np.std(img[..., :3]) > 0.05
    saved = json.loads((out / "reproduction.json").read_text())
    assert saved["tables"]["5.4"][0]["gnss_proposed"]["power_w"] == pytest.approx(
        r.tables["5.4"][0]["gnss_proposed"]["power_w"]
    )


def test_cli_json_matches_the_files_and_text_is_readable(rep, tmp_path, capsys):
    assert (
        main(["reproduce", "--seed", "4", "--trials", "2", "--json", "--out", str(tmp_path)]) == 0
    )
    printed = json.loads(capsys.readouterr().out)
    saved = json.loads((tmp_path / "reproduction.json").read_text())
    assert printed["tables"] == saved["tables"]
    assert printed["seed"] == 4 and len(printed["tables"]["5.4"]) == 6
    assert len(printed["trials"]) == 12
    for key in ("fig_5_6", "fig_5_8"):
        assert Path(printed["figures"][key]).parent == tmp_path
        assert Path(printed["figures"][key]).exists()
    text = rep[0].format_text()
    for word in (
        "Table 5.1",
        "Table 5.2",
        "Table 5.3",
        "Table 5.4",
        "Table 5.5",
        "fig_5_6_fit.png",
    ):
        assert word in text
    # the numbers printed are the table's
    row = rep[0].tables["5.4"][0]
    assert f"{row['gnss_proposed']['power_w']:9.2f}" in text


def test_cli_bad_input(capsys):
    assert main(["reproduce", "--trials", "0"]) == 2
    assert "--trials" in capsys.readouterr().err
    with pytest.raises(ValueError, match="error_model"):
        run_reproduction(seed=0, error_model="laplace", trials_per_condition=1)
