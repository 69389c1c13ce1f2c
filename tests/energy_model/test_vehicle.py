"""The one vehicle (energy_model.vehicle): bounds and finiteness of every field, the defaults,
terrain look-up, vehicle files, and a calibrated vehicle used as it is by the planner and by
trip energy."""

from __future__ import annotations

import json

import numpy as np
import pytest
from numpy.testing import assert_allclose
from pydantic import ValidationError

from energy_model.vehicle import (
    MAX_TERRAIN_NAME,
    Battery,
    UnknownTerrainError,
    Vehicle,
    VehicleError,
    parse_battery,
    parse_vehicle,
    read_vehicle_file,
)

FIELDS = {
    "name": "haul truck",
    "Km": 6.6e-4,
    "Kv": 0.8,
    "Kt": {"road": 436.0, "track": 872.0},
    "mass_kg": 2000.0,
    "drivetrain_efficiency": 0.9,
    "regen_efficiency": 0.6,
    "auxiliary_power_w": 400.0,
    "rotating_mass_factor": 1.05,
    "cruise_speed_mps": 9.0,
}
BATTERY = {"capacity_wh": 40000.0, "soc_initial": 0.9, "soc_min": 0.1, "soc_max": 0.95}
NAN, INF = float("nan"), float("inf")

# (field, bad value, location of the error): every number NaN, infinite, 1e308 and out of its
# physical range.
BAD_VEHICLE = [
    *[(f, v, f"vehicle.{f}") for f in ("Km", "Kv") for v in (NAN, INF, -INF, 1e308, -1.0)],
    *[("mass_kg", v, "vehicle.mass_kg") for v in (NAN, INF, 1e308, 0.0, -5.0)],
    *[("drivetrain_efficiency", v, "vehicle.drivetrain_efficiency")
      for v in (NAN, INF, 1e308, 0.0, -0.1, 1.01)],
    *[("regen_efficiency", v, "vehicle.regen_efficiency") for v in (NAN, INF, 1e308, -0.1, 1.5)],
    *[("auxiliary_power_w", v, "vehicle.auxiliary_power_w") for v in (NAN, INF, 1e308, -1.0)],
    *[("rotating_mass_factor", v, "vehicle.rotating_mass_factor")
      for v in (NAN, INF, 1e308, 0.0, -1.0, 3.5)],
    *[("cruise_speed_mps", v, "vehicle.cruise_speed_mps")
      for v in (NAN, INF, 1e308, 0.0, -1.0, 101.0)],
    ("Kt", {}, "vehicle.Kt"),
    ("Kt", {"road": -1.0}, "vehicle.Kt.road"),
    ("Kt", {"road": 1e308}, "vehicle.Kt.road"),
    ("Kt", {"road": 436.0, "yard": 1.0000001e7}, "vehicle.Kt.yard"),
    ("Kt", {"road": NAN}, "vehicle.Kt.road"),
    ("Kt", {"road": INF}, "vehicle.Kt.road"),
    ("Kt", {"road": 436.0, "yard": "stiff"}, "vehicle.Kt.yard"),
    ("Kt", {"": 436.0}, "vehicle.Kt"),
    ("Kt", {"x" * (MAX_TERRAIN_NAME + 1): 436.0}, "vehicle.Kt"),
    ("Kt", {f"t{i}": 1.0 for i in range(1001)}, "vehicle.Kt"),
    ("Kt", 436.0, "vehicle.Kt"),
    ("name", "x" * 201, "vehicle.name"),
    ("name", 12, "vehicle.name"),
    ("battery", "full", "vehicle.battery"),
    ("battery", {**BATTERY, "capacity_wh": NAN}, "vehicle.battery.capacity_wh"),
    ("battery", {**BATTERY, "soc_min": 0.6, "soc_max": 0.4}, "vehicle.battery"),
    ("colour", "red", "vehicle.colour"),
]  # fmt: skip

BAD_BATTERY = [
    *[("capacity_wh", v, "battery.capacity_wh") for v in (NAN, INF, 1e308, 0.0, -1.0)],
    *[(f, v, f"battery.{f}") for f in ("soc_initial", "soc_min", "soc_max")
      for v in (NAN, INF, -0.1, 1.1)],
    ("soc_min", 0.99, "battery"),  # above soc_max 0.95
    ("voltage_v", 400.0, "battery.voltage_v"),
]  # fmt: skip


@pytest.mark.parametrize(("field", "value", "location"), BAD_VEHICLE)
def test_bad_vehicle_field_is_named(field, value, location):
    data = {**FIELDS, field: value}
    with pytest.raises(VehicleError) as info:
        parse_vehicle(data)
    err = info.value
    assert err.field == location
    assert str(err) == f"{location}: {err.problem}" and err.problem
    assert isinstance(err, ValueError)
    # The model itself raises pydantic's error at the same place.
    with pytest.raises(ValidationError) as raw:
        Vehicle(**data)
    loc = ".".join(str(part) for part in ("vehicle", *raw.value.errors()[0]["loc"]))
    assert loc == location


@pytest.mark.parametrize(("field", "value", "location"), BAD_BATTERY)
def test_bad_battery_field_is_named(field, value, location):
    with pytest.raises(VehicleError) as info:
        parse_battery({**BATTERY, field: value})
    assert info.value.field == location
    with pytest.raises(VehicleError) as info:
        parse_vehicle({**FIELDS, "battery": {**BATTERY, field: value}})
    assert info.value.field == "vehicle." + location


def test_messages_say_what_is_wrong():
    cases = [
        ({**FIELDS, "Km": NAN}, "vehicle.Km: Input should be a finite number"),
        ({**FIELDS, "mass_kg": 1e308}, "vehicle.mass_kg: Input should be less than or equal to"),
        ({**FIELDS, "Kt": {"road": -1.0}}, "vehicle.Kt.road: Input should be greater than or"),
        ({**FIELDS, "Kt": {"": 1.0}}, "vehicle.Kt: terrain labels must have 1 to 100 characters"),
        ({**FIELDS, "Kt": {}}, "vehicle.Kt: Dictionary should have at least 1 item"),
        ({**FIELDS, "colour": "red"}, "vehicle.colour: Extra inputs are not permitted"),
        (
            {**FIELDS, "battery": {**BATTERY, "soc_min": 0.6, "soc_max": 0.4}},
            "vehicle.battery: soc_min must not exceed soc_max (0.6 > 0.4)",
        ),
    ]
    for data, message in cases:
        with pytest.raises(VehicleError) as info:
            parse_vehicle(data)
        assert str(info.value).startswith(message), str(info.value)
    with pytest.raises(VehicleError, match=r"^fleet\[2\]\.vehicle\.Kv: ") as info:
        parse_vehicle({**FIELDS, "Kv": -1.0}, field="fleet[2].vehicle")
    with pytest.raises(VehicleError, match=r"^vehicle: must be a JSON object, got list$"):
        parse_vehicle([FIELDS])
    with pytest.raises(VehicleError, match=r"^battery: must be a JSON object, got float$"):
        parse_battery(0.5)
    # Several problems: the first is named, the others counted.
    with pytest.raises(VehicleError, match=r"\(and 2 more problems\)$") as info:
        parse_vehicle({**FIELDS, "Km": -1.0, "Kv": -1.0, "mass_kg": 0.0})
    assert info.value.field == "vehicle.Km"


@pytest.mark.parametrize("missing", ["Km", "Kv", "Kt", "mass_kg", "drivetrain_efficiency"], ids=str)
def test_required_fields(missing):
    data = {k: v for k, v in FIELDS.items() if k != missing}
    with pytest.raises(VehicleError, match=f"^vehicle.{missing}: Field required$"):
        parse_vehicle(data)


def test_documented_defaults():
    v = Vehicle(Km=6.6e-4, Kv=0.8, Kt={"road": 436.0}, mass_kg=2000.0, drivetrain_efficiency=0.9)
    assert v.regen_efficiency == 0.0  # nothing promised that may not be recovered
    assert v.auxiliary_power_w == 0.0
    assert v.rotating_mass_factor == 1.0
    assert v.cruise_speed_mps is None and v.battery is None and v.name is None
    assert parse_vehicle(v.model_dump(exclude_none=True)) == v
    for name, value in (("regen_efficiency", 0.0), ("auxiliary_power_w", 0.0),
                        ("rotating_mass_factor", 1.0)):  # fmt: skip
        assert Vehicle.model_fields[name].default == value
    assert Vehicle.model_fields["drivetrain_efficiency"].is_required()
    assert Battery(capacity_wh=1000.0, soc_initial=0.5).model_dump() == {
        "capacity_wh": 1000.0, "soc_initial": 0.5, "soc_min": 0.0, "soc_max": 1.0,
    }  # fmt: skip


def test_limits_are_accepted():
    edge = {
        **FIELDS,
        "Km": 0.0,
        "Kv": 0.0,
        "Kt": {"x" * MAX_TERRAIN_NAME: 0.0, "y": 1e7},
        "mass_kg": 1e6,
        "drivetrain_efficiency": 1.0,
        "regen_efficiency": 1.0,
        "auxiliary_power_w": 1e7,
        "rotating_mass_factor": 3.0,
        "cruise_speed_mps": 100.0,
        "battery": {"capacity_wh": 1e9, "soc_initial": 0.0, "soc_min": 0.3, "soc_max": 0.3},
    }
    v = parse_vehicle(edge)
    assert v.kt("y") == 1e7 and v.battery.soc_min == v.battery.soc_max == 0.3
    assert parse_vehicle({**FIELDS, "Km": 1e3, "Kv": 1e4}).Kv == 1e4
    assert parse_vehicle({**FIELDS, "mass_kg": 3}).mass_kg == 3.0  # an integer is a number


def test_frozen_and_the_same_object_back():
    v = parse_vehicle(FIELDS)
    assert parse_vehicle(v) is v
    with pytest.raises(ValidationError):
        v.Km = 1.0
    b = parse_battery(BATTERY)
    assert parse_battery(b) is b
    with pytest.raises(ValidationError):
        b.soc_initial = 0.2


def test_kt_and_single_terrain():
    two = parse_vehicle(FIELDS)
    assert two.kt("track") == 872.0 and two.single_terrain("road") == "road"
    one = parse_vehicle({**FIELDS, "Kt": {"haul_road": 436.0}})
    assert one.kt() == 436.0 and one.single_terrain() == "haul_road"
    assert one.kt("haul_road") == 436.0

    with pytest.raises(UnknownTerrainError) as info:
        two.kt()
    err = info.value
    assert err.terrain is None and err.known == ("road", "track") and err.field == "terrain"
    assert str(err) == "terrain: the vehicle has several Kt terrains (road, track): name one"
    with pytest.raises(UnknownTerrainError) as info:
        two.single_terrain("sand")
    err = info.value
    assert err.terrain == "sand"
    assert str(err) == (
        "terrain: terrain 'sand' has no Kt in the vehicle (vehicle.Kt has: road, track)"
    )
    # One error, three ways to catch it.
    assert isinstance(err, VehicleError) and isinstance(err, KeyError)
    assert isinstance(err, ValueError)
    with pytest.raises(UnknownTerrainError, match="'road'"):
        one.kt("road")
    with pytest.raises(UnknownTerrainError, match="several"):
        two.tractive()
    assert two.tractive("track").Kt == 872.0


def test_with_battery_and_physics_key():
    v = parse_vehicle(FIELDS)
    charged = v.with_battery(BATTERY)
    assert isinstance(charged.battery, Battery) and charged.battery.soc_max == 0.95
    assert v.battery is None  # a new vehicle, this one unchanged
    assert charged.with_battery(None).battery is None
    assert v.with_battery(Battery(**BATTERY)) == charged
    with pytest.raises(VehicleError, match=r"^battery\.soc_initial: "):
        v.with_battery({**BATTERY, "soc_initial": 2.0})
    # The key changes with every field of the physics, not with the name or the battery.
    assert charged.physics_key() == v.physics_key()
    assert v.model_copy(update={"name": "other"}).physics_key() == v.physics_key()
    for field, value in (("regen_efficiency", 0.5), ("Kt", {"road": 436.0}),
                         ("cruise_speed_mps", 8.0), ("rotating_mass_factor", 1.0)):  # fmt: skip
        assert parse_vehicle({**FIELDS, field: value}).physics_key() != v.physics_key()
    assert json.loads(v.physics_key())["Km"] == 6.6e-4


def test_vehicle_with_a_battery_is_accepted():
    v = parse_vehicle({**FIELDS, "battery": BATTERY})
    assert v.battery == Battery(**BATTERY)
    assert parse_vehicle(json.loads(v.model_dump_json())) == v
    w = Vehicle(**{**FIELDS, "battery": Battery(**BATTERY)})
    assert w == v


# ----------------------------------------------------------------------------- vehicle files


def test_read_a_bare_vehicle_file(tmp_path):
    path = tmp_path / "vehicle.json"
    path.write_text(json.dumps({**FIELDS, "battery": BATTERY}), encoding="utf-8")
    vehicle, scale = read_vehicle_file(path)
    assert vehicle == parse_vehicle({**FIELDS, "battery": BATTERY}) and scale is None
    assert read_vehicle_file(str(path))[0] == vehicle


def test_read_a_calibration_result(tmp_path):
    path = tmp_path / "calibration.json"
    result = {"vehicle": FIELDS, "parameters": {"Km": 6.6e-4}, "gnss_speed_scale": 0.981}
    path.write_text(json.dumps(result), encoding="utf-8")
    vehicle, scale = read_vehicle_file(path)
    assert vehicle == parse_vehicle(FIELDS) and scale == 0.981
    path.write_text(json.dumps({**result, "gnss_speed_scale": None}), encoding="utf-8")
    assert read_vehicle_file(path)[1] is None
    path.write_text(json.dumps({**result, "gnss_speed_scale": 1}), encoding="utf-8")
    assert read_vehicle_file(path)[1] == 1.0


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("{not json", "not valid JSON"),
        ("[1, 2]", "vehicle: must be a JSON object, got list"),
        ('"car"', "vehicle: must be a JSON object, got str"),
        (json.dumps({**FIELDS, "Kv": -1.0}), "vehicle.Kv: Input should be greater than"),
        (json.dumps({"vehicle": {**FIELDS, "Kt": {}}}), "vehicle.Kt: Dictionary should"),
        (json.dumps({"vehicle": FIELDS, "gnss_speed_scale": "0.98"}),
         "gnss_speed_scale: must be a number, got '0.98'"),
        (json.dumps({"vehicle": FIELDS, "gnss_speed_scale": True}),
         "gnss_speed_scale: must be a number, got True"),
    ],
)  # fmt: skip
def test_bad_vehicle_files_name_the_file_and_field(tmp_path, content, message):
    path = tmp_path / "vehicle.json"
    path.write_text(content, encoding="utf-8")
    with pytest.raises(VehicleError) as info:
        read_vehicle_file(path)
    assert str(info.value).startswith(f"{path}: {message}"), str(info.value)
    assert info.value.field.startswith(str(path))


def test_unreadable_vehicle_files(tmp_path):
    with pytest.raises(VehicleError, match="vehicle file not found") as info:
        read_vehicle_file(tmp_path / "none.json")
    assert info.value.field == str(tmp_path / "none.json")
    binary = tmp_path / "binary.json"
    binary.write_bytes(b"\xff\xfe\x00{")
    with pytest.raises(VehicleError, match="cannot read vehicle file"):
        read_vehicle_file(binary)
    with pytest.raises(VehicleError, match="cannot read vehicle file"):
        read_vehicle_file(tmp_path)  # a directory


# --------------------------------------------- a calibrated vehicle, used as it is everywhere

TRUE = Vehicle(
    Km=5.0e-4, Kv=0.38, Kt={"road": 215.0}, mass_kg=1919.0, drivetrain_efficiency=0.93,
    regen_efficiency=0.85, auxiliary_power_w=450.0,
)  # fmt: skip
ORIGIN = (43.87, 125.28, 0.0)


def _drive(seed, n=600):
    """A 1 Hz drive with stops, exact on-board speed, positions and measured battery power."""
    from energy_model.gnss import enu_to_geodetic
    from energy_model.power import battery_power
    from energy_model.trace import Trace

    rng = np.random.default_rng(seed)
    t = np.arange(n, dtype=float)
    v = np.clip(12.0 + 9.0 * np.sin(2 * np.pi * t / 150.0 + seed), 0.0, None)
    v += 2.0 * np.sin(2 * np.pi * t / 31.0) * (v > 0)
    v = np.clip(v, 0.0, None)
    a = np.gradient(v, t)
    s = np.r_[0.0, np.cumsum(0.5 * (v[1:] + v[:-1]))]
    lat, lon, _ = enu_to_geodetic(s, np.zeros(n), origin=ORIGIN)
    p = battery_power(TRUE, v, a) + 100.0 * rng.standard_normal(n)
    channels = {"speed_mps": v, "power_w": p}
    return Trace(t, lat, lon, np.full(n, 200.0), channels=channels, name=f"d{seed}"), p


@pytest.fixture(scope="module")
def calibrated():
    from energy_model.calibration import calibrate

    return calibrate([_drive(seed)[0] for seed in range(4)], mass_kg=TRUE.mass_kg)


def test_calibrated_vehicle_is_a_vehicle(calibrated):
    v = calibrated.vehicle
    assert type(v) is Vehicle
    assert set(v.Kt) == {"road"} and v.cruise_speed_mps == 10.0
    assert_allclose(v.kt(), TRUE.kt(), rtol=0.1)
    assert_allclose(v.regen_efficiency, TRUE.regen_efficiency, rtol=0.1)
    assert parse_vehicle(calibrated.to_dict()["vehicle"]) == v
    assert parse_vehicle(json.loads(json.dumps(calibrated.to_dict()))["vehicle"]) == v


def test_calibration_result_file_is_a_vehicle_file(calibrated, tmp_path):
    path = tmp_path / "calibration.json"
    path.write_text(json.dumps(calibrated.to_dict()), encoding="utf-8")
    vehicle, scale = read_vehicle_file(path)
    assert vehicle == calibrated.vehicle
    assert scale == calibrated.gnss_speed_scale
    # Exact on-board speed: 1 up to the rectangle sum of the speed against the trapezoid
    # positions of the simulation.
    assert_allclose(scale, 1.0, rtol=5e-3)


def test_calibrated_vehicle_drives_the_planner_and_trip_energy(calibrated):
    import planner
    from energy_model.power import battery_power
    from energy_model.trip_energy import estimate_trip_energy

    vehicle = calibrated.vehicle
    network = {
        "nodes": [
            {"id": "depot", "x_m": 0.0, "y_m": 0.0, "elevation_m": 100.0},
            {"id": "pit", "x_m": 3000.0, "y_m": 0.0, "elevation_m": 160.0},
        ],
        "edges": [{"source": "depot", "target": "pit", "terrain": "road", "length_m": 3000.0}],
    }
    answer = planner.plan(
        {"network": network, "vehicle": vehicle, "battery": BATTERY, "origin": "depot",
         "destination": "pit", "objective": "energy", "payload_kg": 300.0}
    )  # fmt: skip
    assert answer.feasible and answer.path == ["depot", "pit"]
    v = vehicle.cruise_speed_mps
    p = battery_power(vehicle, v, 0.0, np.arcsin(60.0 / 3000.0), 300.0, terrain="road")
    assert_allclose(answer.energy_wh, p * 3000.0 / v / 3600.0, rtol=1e-12)
    # The same vehicle with its battery, and as JSON fields, plans the same route.
    carried = planner.plan(
        {"network": network, "vehicle": vehicle.with_battery(BATTERY), "origin": "depot",
         "destination": "pit", "objective": "energy", "payload_kg": 300.0}
    )  # fmt: skip
    as_json = planner.plan(
        {"network": network, "vehicle": json.loads(vehicle.model_dump_json()),
         "battery": BATTERY, "origin": "depot", "destination": "pit", "objective": "energy",
         "payload_kg": 300.0}
    )  # fmt: skip
    assert carried.energy_wh == as_json.energy_wh == answer.energy_wh

    trace, measured = _drive(9)
    est = estimate_trip_energy(trace, vehicle, method="can_speed")
    assert_allclose(est.energy_wh, measured.sum() / 3600.0, rtol=0.02)
    again = estimate_trip_energy(trace, vehicle.model_dump(), method="can_speed")
    assert again.energy_wh == est.energy_wh


@pytest.mark.parametrize(
    "field, value",
    [("Km", True), ("Kv", "0.5"), ("mass_kg", "2000"), ("regen_efficiency", False)],
)
def test_numbers_are_numbers(field, value):
    """A boolean or a numeric string is not a number: the field is named, nothing coerced."""
    data = {
        "Km": 1e-4,
        "Kv": 0.5,
        "Kt": {"road": 300.0},
        "mass_kg": 2000.0,
        "drivetrain_efficiency": 0.9,
        field: value,
    }
    with pytest.raises(VehicleError) as info:
        parse_vehicle(data)
    assert info.value.field == f"vehicle.{field}"


def test_kt_force_is_a_number():
    data = {"Km": 0, "Kv": 0, "Kt": {"road": True}, "mass_kg": 1, "drivetrain_efficiency": 1}
    with pytest.raises(VehicleError) as info:
        parse_vehicle(data)
    assert info.value.field == "vehicle.Kt.road"
