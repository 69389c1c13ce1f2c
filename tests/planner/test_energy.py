"""Per-edge energy against a scalar evaluation of the tractive model; charging time."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import quad

from energy_model.power import battery_power
from energy_model.tractive import GRAVITY_MPS2, TractiveModel
from energy_model.vehicle import Vehicle
from planner import NetworkFormatError, UnknownTerrain, load_network
from planner.energy import charge_time_s, edge_energy_wh, edge_time_s

VEHICLE = {
    "Km": 6.6e-4,
    "Kv": 0.8,
    "Kt": {"road": 436.0, "track": 872.0},
    "mass_kg": 2000.0,
    "drivetrain_efficiency": 0.9,
    "regen_efficiency": 0.6,
    "auxiliary_power_w": 400.0,
    "cruise_speed_mps": 9.0,
}


def hill():
    nodes = [
        {"id": "low", "x_m": 0.0, "y_m": 0.0, "elevation_m": 0.0},
        {"id": "high", "x_m": 800.0, "y_m": 0.0, "elevation_m": 60.0},
        {"id": "flat", "x_m": 800.0, "y_m": 500.0, "elevation_m": 60.0},
    ]
    edges = [
        {"source": "low", "target": "high", "terrain": "road", "speed_mps": 8.0},
        {"source": "high", "target": "low", "terrain": "road", "speed_mps": 12.0},
        {"source": "high", "target": "flat", "terrain": "track"},
        {"source": "flat", "target": "high", "terrain": "track", "length_m": 650.0},
    ]
    return load_network({"nodes": nodes, "edges": edges})


def reference_energy(net, vehicle, payload):
    """Edge by edge with TractiveModel (Eq. 3.2) and the planner's Kt_edge rule."""
    out = []
    m = vehicle["mass_kg"] + payload
    for k, (s, t) in enumerate(net.edge_keys):
        d = net.graph.edges[s, t]
        dz = net.graph.nodes[t]["elevation_m"] - net.graph.nodes[s]["elevation_m"]
        sin = dz / d["length_m"]
        cos = math.sqrt(1 - sin * sin)
        kt = (
            vehicle["Kt"][d["terrain"]] * (m / vehicle["mass_kg"]) * cos
            + m * GRAVITY_MPS2 * sin / vehicle["drivetrain_efficiency"]
        )
        v = d["speed_mps"] or vehicle["cruise_speed_mps"]
        p = TractiveModel(Km=vehicle["Km"], Kv=vehicle["Kv"], Kt=kt).power(v)
        if p < 0:
            p *= vehicle["regen_efficiency"]
        out.append((p + vehicle["auxiliary_power_w"]) * d["length_m"] / v / 3600.0)
        assert k == net.edge_index[(s, t)]
    return np.array(out)


@pytest.mark.parametrize("payload", [0.0, 500.0, 3000.0])
def test_edge_energy_matches_scalar_model(payload):
    net = hill()
    e = edge_energy_wh(net, VEHICLE, payload)
    assert_allclose(e, reference_energy(net, VEHICLE, payload), rtol=1e-12)
    # downhill at 6 % regenerates more than the auxiliaries use
    assert e[net.edge_index[("high", "low")]] < 0
    # heavier costs more uphill
    assert e[0] > edge_energy_wh(net, VEHICLE, max(0.0, payload - 100.0))[0] or payload == 0


def test_flat_edge_is_eq_3_2_times_time():
    net = hill()
    k = net.edge_index[("high", "flat")]
    p = TractiveModel(Km=6.6e-4, Kv=0.8, Kt=872.0).power(9.0)
    assert_allclose(edge_energy_wh(net, VEHICLE)[k], (p + 400.0) * 500.0 / 9.0 / 3600.0)
    assert_allclose(edge_time_s(net, VEHICLE)[k], 500.0 / 9.0)


def test_regen_share_and_cache():
    net = hill()
    no_regen = dict(VEHICLE, regen_efficiency=0.0)
    k = net.edge_index[("high", "low")]
    e0 = edge_energy_wh(net, no_regen)[k]
    e6 = edge_energy_wh(net, VEHICLE)[k]
    aux = 400.0 * net.length_m[k] / 12.0 / 3600.0
    assert_allclose(e0, aux)  # all negative tractive power lost
    assert_allclose(
        (e6 - aux) / 0.6, (edge_energy_wh(net, dict(VEHICLE, regen_efficiency=1.0))[k] - aux)
    )
    assert edge_energy_wh(net, VEHICLE) is edge_energy_wh(net, VEHICLE)
    with pytest.raises(ValueError):
        edge_energy_wh(net, VEHICLE)[0] = 1.0  # read-only cached array


def test_vehicle_and_its_json_fields_give_the_same_energy():
    """planner.models.Vehicle is the one energy_model Vehicle; a dict of its fields, the
    Vehicle and its JSON round trip give the same edge energies and times."""
    from planner import models

    assert models.Vehicle is Vehicle
    net = hill()
    vehicle = Vehicle(**VEHICLE)
    back = Vehicle.model_validate_json(vehicle.model_dump_json())
    for payload in (0.0, 500.0):
        e = edge_energy_wh(net, VEHICLE, payload)
        np.testing.assert_array_equal(edge_energy_wh(net, vehicle, payload), e)
        np.testing.assert_array_equal(edge_energy_wh(net, back, payload), e)
    np.testing.assert_array_equal(edge_time_s(net, vehicle), edge_time_s(net, VEHICLE))


@pytest.mark.parametrize("payload", [0.0, 800.0])
def test_edge_energy_is_battery_power_times_time(payload):
    """Each edge: energy_model.power.battery_power at zero acceleration, on the edge's slope
    and terrain, times length / speed."""
    net = hill()
    vehicle = Vehicle(**VEHICLE)
    got = edge_energy_wh(net, vehicle, payload)
    for k, (s, t) in enumerate(net.edge_keys):
        d = net.graph.edges[s, t]
        dz = net.graph.nodes[t]["elevation_m"] - net.graph.nodes[s]["elevation_m"]
        v = d["speed_mps"] or vehicle.cruise_speed_mps
        slope = math.asin(dz / d["length_m"])
        p = battery_power(vehicle, v, 0.0, slope, payload, terrain=d["terrain"])
        assert_allclose(got[k], p * d["length_m"] / v / 3600.0, rtol=1e-12)


def test_default_regen_recovers_nothing():
    """A vehicle that does not state regen_efficiency recovers nothing downhill (the
    Vehicle's default, 0): the descent costs the auxiliary load alone."""
    net = hill()
    k = net.edge_index[("high", "low")]
    unstated = {key: value for key, value in VEHICLE.items() if key != "regen_efficiency"}
    assert Vehicle(**unstated).regen_efficiency == 0.0
    e = edge_energy_wh(net, unstated)
    assert_allclose(e[k], 400.0 * net.length_m[k] / 12.0 / 3600.0, rtol=1e-12)
    np.testing.assert_array_equal(e, edge_energy_wh(net, dict(VEHICLE, regen_efficiency=0.0)))


def test_unknown_terrain_names_edge_and_terrain():
    net = hill()
    vehicle = dict(VEHICLE, Kt={"road": 436.0})
    with pytest.raises(UnknownTerrain) as info:
        edge_energy_wh(net, vehicle)
    msg = str(info.value)
    assert "'track'" in msg and "'high' -> 'flat'" in msg and info.value.field == "edges[2].terrain"
    assert isinstance(info.value, KeyError)


def test_missing_speed_without_cruise_speed():
    net = hill()
    with pytest.raises(NetworkFormatError, match="cruise_speed_mps"):
        edge_time_s(net, dict(VEHICLE, cruise_speed_mps=None))
    with pytest.raises(NetworkFormatError, match="payload_kg"):
        edge_energy_wh(net, VEHICLE, -1.0)
    with pytest.raises(NetworkFormatError, match="vehicle.Km"):
        edge_energy_wh(net, dict(VEHICLE, Km=-1.0))


@pytest.mark.parametrize("a, b", [(0.1, 0.9), (0.0, 1.0), (0.5, 0.55), (0.3, 0.3)])
def test_constant_charger_time(a, b):
    assert_allclose(charge_time_s(50000.0, None, 40000.0, a, b), (b - a) * 40000 * 3600 / 50000)


CURVE = [[0.0, 50000.0], [0.6, 50000.0], [0.8, 30000.0], [1.0, 5000.0]]


@pytest.mark.parametrize("a, b", [(0.1, 0.9), (0.0, 1.0), (0.65, 0.7), (0.85, 0.95), (0.2, 0.5)])
@pytest.mark.parametrize("rated", [50000.0, 40000.0])
def test_curved_charger_time_matches_quadrature(a, b, rated):
    C = 40000.0

    def power(q):
        return min(rated, float(np.interp(q, [p[0] for p in CURVE], [p[1] for p in CURVE])))

    ref = quad(lambda q: C * 3600.0 / power(q), a, b, points=[0.6, 0.7, 0.8, 0.65], limit=200)[0]
    assert_allclose(charge_time_s(rated, CURVE, C, a, b), ref, rtol=1e-9)


def test_charge_time_bad_input():
    with pytest.raises(ValueError, match="soc_to"):
        charge_time_s(1000.0, None, 100.0, 0.5, 0.4)
    with pytest.raises(ValueError, match="power_w"):
        charge_time_s(0.0, None, 100.0, 0.1, 0.4)
    with pytest.raises(ValueError, match="soc_from"):
        charge_time_s(10.0, None, 100.0, -0.1, 0.4)
