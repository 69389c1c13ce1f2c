"""Observations from a trace run the GNSS kinematics pipeline once, as the former three runs did.

``observations_from_trace`` used to run ``gnss_kinematics`` up to three times (automatic
queue, a fixed-queue fallback, then again with the acceleration queue raised to its floor);
it now chooses the queue first and runs the stages once on one projection. The kinematics
must equal those of the former sequence (rtol 1e-12).
"""

from __future__ import annotations

import math
from unittest import mock

import numpy as np
import pytest
from numpy.testing import assert_allclose

import energy_model.kinematics as kinematics
from energy_model.gnss import geodetic_to_enu
from energy_model.kinematics import gnss_kinematics
from energy_model.trace import Trace
from planner.network import load_network, local_projection
from planner.observations import observations_from_trace

VEHICLE = {
    "Km": 1e-4,
    "Kv": 0.6,
    "Kt": {"road": 300.0},
    "mass_kg": 2000.0,
    "drivetrain_efficiency": 0.9,
    "regen_efficiency": 0.6,
    "auxiliary_power_w": 300.0,
}
LAT0, LON0, R = 47.0, 8.0, 6371000.0


def _network():
    """A -> B -> C, 500 m east then 500 m north, with geodetic node positions."""
    pts = {"A": (0.0, 0.0), "B": (500.0, 0.0), "C": (500.0, 500.0)}
    nodes = [
        {
            "id": k,
            "lat_deg": LAT0 + math.degrees(y / R),
            "lon_deg": LON0 + math.degrees(x / (R * math.cos(math.radians(LAT0)))),
        }
        for k, (x, y) in pts.items()
    ]
    edges = [{"source": "A", "target": "B", "terrain": "road"}]
    edges.append({"source": "B", "target": "C", "terrain": "road"})
    return load_network({"nodes": nodes, "edges": edges})


def _drive(net, n, sigma_m, seed, speed_mps=8.0):
    rng = np.random.default_rng(seed)
    xy = np.array([[net.graph.nodes[k]["x_m"], net.graph.nodes[k]["y_m"]] for k in "ABC"])
    seg = np.hypot(*np.diff(xy, axis=0).T)
    cum = np.r_[0.0, np.cumsum(seg)]
    t = np.arange(float(n))
    s = np.minimum(speed_mps * t, cum[-1])
    x = np.interp(s, cum, xy[:, 0]) + rng.normal(0.0, sigma_m, n)
    y = np.interp(s, cum, xy[:, 1]) + rng.normal(0.0, sigma_m, n)
    lat = np.array([net.graph.nodes[k]["lat_deg"] for k in net.node_ids])
    lon = np.array([net.graph.nodes[k]["lon_deg"] for k in net.node_ids])
    lo, la = local_projection(lat, lon).transform(x, y, direction="INVERSE")
    return Trace(time_s=t, lat_deg=np.asarray(la), lon_deg=np.asarray(lo))


def _former_kinematics(trace, Q=None, target_velocity_variance=0.1, acceleration_Q=12):
    """The former sequence of up to three full runs of ``gnss_kinematics``."""
    try:
        kin = gnss_kinematics(trace, Q=Q, target_velocity_variance=target_velocity_variance)
    except ValueError:
        if Q is not None:
            raise
        kin = gnss_kinematics(trace, Q=min(10, len(trace) - 2))
    qa = min(max(kin.Q, acceleration_Q), len(trace) - 2)
    if qa != kin.acceleration_Q:
        kin = gnss_kinematics(trace, Q=kin.Q, acceleration_Q=qa)
    return kin


@pytest.mark.parametrize(
    "n, sigma_m, kwargs",
    [
        (150, 1.5, {}),
        (150, 0.3, {}),
        (150, 1.5, {"Q": 4}),
        (150, 1.5, {"Q": 20, "acceleration_Q": 5}),
        (150, 0.0, {"target_velocity_variance": 1.0}),
    ],
)
def _observe(net, trace, **kwargs):
    """Observations, the number of projections and the kinematics of each pipeline pass."""
    real = kinematics.along_track_kinematics
    passes = []

    def spy(*args, **kw):
        passes.append((kw, real(*args, **kw)))
        return passes[-1][1]

    with (
        mock.patch.object(kinematics, "geodetic_to_enu", wraps=geodetic_to_enu) as projections,
        mock.patch.object(kinematics, "along_track_kinematics", side_effect=spy),
    ):
        obs = observations_from_trace(net, trace, VEHICLE, **kwargs)
    return obs, projections.call_count, passes


@pytest.mark.parametrize(
    "sigma_m, kwargs",
    [
        (1.5, {}),
        (0.3, {}),
        (1.5, {"Q": 4}),
        (1.5, {"Q": 20, "acceleration_Q": 5}),
        (0.0, {"target_velocity_variance": 1.0}),
    ],
)
def test_one_pass_equals_the_former_runs(sigma_m, kwargs):
    net = _network()
    trace = _drive(net, 150, sigma_m, seed=7)
    obs, n_projections, passes = _observe(net, trace, **kwargs)
    assert n_projections == 1
    assert len(passes) == 1
    kin = passes[0][1]
    former = _former_kinematics(trace, **kwargs)
    for field in ("speed_mps", "acceleration_mps2", "slope_rad"):
        assert_allclose(getattr(kin, field), getattr(former, field), rtol=1e-12, atol=1e-12)
    assert (kin.Q, kin.acceleration_Q) == (former.Q, former.acceleration_Q)
    assert [(o["source"], o["target"]) for o in obs] == [("A", "B"), ("B", "C")]


def test_fallback_queue_when_the_automatic_choice_fails():
    """The automatic queue raising falls back to ``Q = min(10, n - 2)``, as before."""
    net = _network()
    trace = _drive(net, 150, 1.5, seed=3)

    def fail(*args, **kwargs):
        raise ValueError("no queue reaches the target")

    with mock.patch("energy_model.noise.auto_queue_size", side_effect=fail):
        _, n_projections, passes = _observe(net, trace)
        former = _former_kinematics(trace)
    assert n_projections == 1 and len(passes) == 1
    kw, kin = passes[0]
    assert (kw["Q"], kw["acceleration_Q"]) == (10, 12)
    assert (kin.Q, kin.acceleration_Q) == (former.Q, former.acceleration_Q) == (10, 12)
    assert_allclose(kin.speed_mps, former.speed_mps, rtol=1e-12, atol=1e-12)
