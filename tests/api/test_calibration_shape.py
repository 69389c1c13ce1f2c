"""One JSON shape of a calibration result: ``POST /v1/calibrations`` with series answers
:func:`api.services.calibrations.series_document` of the library's result (what
``evplan calibrate --json`` prints), plus the stored vehicle's id and version."""

from __future__ import annotations

from fastapi.testclient import TestClient

from api.app import create_app
from api.schemas.responses import CalibrationResponse
from api.services.calibrations import series_document, trials_document
from tests.api.test_app import calibration_request, monitored_drives


def test_http_series_calibration_is_the_library_document():
    from energy_model.calibration import calibrate
    from energy_model.trace import Trace

    drives = monitored_drives()
    base = {"mass_kg": 2000.0, "drivetrain_efficiency": 0.9}
    with TestClient(create_app(None)) as c:
        r = c.post("/v1/calibrations", json={"series": drives, "vehicle": base})
    assert r.status_code == 200, r.text
    http = r.json()
    traces = [
        Trace(d["time_s"], d["lat_deg"], d["lon_deg"], channels={"power_w": d["power_w"]})
        for d in drives
    ]
    lib = series_document(calibrate(traces, mass_kg=2000.0, speed_source="gnss"))
    assert set(http) == set(lib) | {"vehicle_id", "version"}
    for key, value in lib.items():
        if key != "vehicle":  # the HTTP vehicle is the request's base with the fitted values
            assert http[key] == value, key
    for key in ("Km", "Kv", "Kt", "drivetrain_efficiency", "regen_efficiency"):
        assert http["vehicle"][key] == lib["vehicle"][key], key
    assert http["speed_source"] == "gnss" and http["trials"] == http["n_units"] == 3


def test_every_document_has_the_response_fields():
    from energy_model.identification import identify_parameters

    fields = set(CalibrationResponse.model_fields) - {"vehicle_id", "version"}
    trials = calibration_request()["trials"]
    fit = identify_parameters(
        [t["mean_speed_mps"] for t in trials],
        [t["mean_power_w"] for t in trials],
        [t["terrain"] for t in trials],
    )
    means = trials_document(fit, len(trials))
    # every key of the response, so that the command line prints what the HTTP API answers
    assert set(means) == fields
    assert means["note"] is None and means["fixed"] is None and means["parameters"] is None
    CalibrationResponse.model_validate(means)
