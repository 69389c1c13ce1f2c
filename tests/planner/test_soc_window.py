"""The battery window: a start above ``soc_max`` is refused where the battery is read (the
model caps the charge at ``soc_max``, so the start is not a state a plan can represent); a
start below the reserve is planned as infeasible, with the reason."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

import planner
from energy_model.vehicle import Battery, Vehicle, VehicleError, parse_battery, parse_vehicle
from planner.errors import NetworkFormatError

from .reference import unit_vehicle

LINE = {
    "nodes": [{"id": c, "x_m": 1000.0 * i, "y_m": 0.0} for i, c in enumerate("abc")],
    "edges": [{"source": u, "target": v, "terrain": "t"} for u, v in ["ab", "bc"]],
}
VEHICLE = unit_vehicle()


def bat(soc_initial, soc_max=0.8, soc_min=0.1) -> dict:
    return {
        "capacity_wh": 5000.0,
        "soc_initial": soc_initial,
        "soc_min": soc_min,
        "soc_max": soc_max,
    }


@pytest.mark.parametrize(("soc_initial", "soc_max"), [(0.9, 0.8), (1.0, 0.99), (0.5, 0.0)])
def test_battery_above_soc_max_is_refused_at_soc_initial(soc_initial, soc_max):
    with pytest.raises(ValidationError) as err:
        Battery(**bat(soc_initial, soc_max, soc_min=0.0))
    (e,) = err.value.errors()
    assert e["loc"] == ("soc_initial",)
    assert f"soc_initial {soc_initial} is above soc_max {soc_max}" in e["msg"]
    assert "caps the state of charge at soc_max" in e["msg"]
    assert "give soc_max >= soc_initial" in e["msg"]


def test_parsers_and_the_vehicle_name_the_field():
    with pytest.raises(VehicleError) as err:
        parse_battery(bat(0.9))
    assert err.value.field == "battery.soc_initial"
    with pytest.raises(VehicleError) as err:
        parse_vehicle({**VEHICLE, "battery": bat(0.9)})
    assert err.value.field == "vehicle.battery.soc_initial"
    with pytest.raises(ValidationError) as err:
        Vehicle.model_validate_json(
            '{"Km": 0, "Kv": 0, "Kt": {"t": 1}, "mass_kg": 1, "drivetrain_efficiency": 1, '
            '"battery": {"capacity_wh": 1, "soc_initial": 1, "soc_max": 0.5}}'
        )
    assert err.value.errors()[0]["loc"] == ("battery", "soc_initial")


@pytest.mark.parametrize("where", ["query", "vehicle"])
def test_plan_refuses_a_start_above_soc_max(where):
    q = {"network": LINE, "vehicle": dict(VEHICLE), "origin": "a", "destination": "c"}
    if where == "query":
        q["battery"] = bat(0.9)
    else:
        q["vehicle"]["battery"] = bat(0.9)
    with pytest.raises(NetworkFormatError) as err:
        planner.plan(q)
    assert err.value.field == f"{'' if where == 'query' else 'vehicle.'}battery.soc_initial"
    assert "above soc_max" in str(err.value)


def test_a_start_at_soc_max_draws_what_the_drive_takes():
    ans = planner.plan({"network": LINE, "vehicle": VEHICLE, "battery": bat(0.8), "origin": "a",
                        "destination": "c"})  # fmt: skip
    assert ans.feasible
    assert ans.energy_wh == pytest.approx(2 * 1000.0)  # 3600 N over 2 km
    assert ans.soc_final == pytest.approx(0.8 - 2000.0 / 5000.0)


def test_a_start_below_the_reserve_is_an_infeasible_answer():
    ans = planner.plan({"network": LINE, "vehicle": VEHICLE, "battery": bat(0.05),
                        "origin": "a", "destination": "c"})  # fmt: skip
    assert not ans.feasible and not ans.unreachable
    assert "starts below its reserve (0.05 < soc_min 0.1)" in ans.reason
