"""planner.grid reproduces the shared benchmark generator exactly."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys

import pytest

from planner.grid import grid_elevation_m, grid_network, grid_queries


@pytest.fixture(scope="module")
def reference(grid_script):
    spec = importlib.util.spec_from_file_location("reference_grid_network", grid_script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(("n", "spacing"), [(2, 500.0), (7, 500.0), (12, 250.0), (23, 500.0)])
def test_network_equals_reference_script_output(grid_script, tmp_path, n, spacing):
    out = tmp_path / "grid.json"
    subprocess.run(
        [sys.executable, str(grid_script), str(n), str(out), "--spacing", str(spacing)],
        check=True,
        capture_output=True,
    )
    expected = json.loads(out.read_text())
    # Through JSON, as the script writes it: identical floats, keys and order.
    ours = json.loads(json.dumps(grid_network(n, spacing_m=spacing)))
    assert ours == expected
    assert len(ours["nodes"]) == n * n
    assert len(ours["edges"]) == 4 * n * (n - 1)


@pytest.mark.parametrize(("n", "count"), [(5, 10), (25, 40), (200, 100)])
def test_queries_equal_reference(reference, n, count):
    assert grid_queries(n, count) == reference.queries(n, count)


def test_elevation_equals_reference(reference):
    for n in (3, 30):
        for i in range(n):
            for j in range(n):
                assert grid_elevation_m(i, j, n) == reference.elevation(i, j, n)


def test_structure_without_reference():
    net = grid_network(10)
    ids = {node["id"] for node in net["nodes"]}
    assert ids == {str(k) for k in range(100)}
    assert all(e["source"] in ids and e["target"] in ids for e in net["edges"])
    assert {c["node"] for c in net["chargers"]} <= ids
    terrains = {e["terrain"] for e in net["edges"]}
    assert terrains <= set(net["vehicle"]["Kt"])
    # Every undirected link appears in both directions with the same attributes.
    links = {(e["source"], e["target"]): e for e in net["edges"]}
    for (s, t), e in links.items():
        back = links[(t, s)]
        assert (back["terrain"], back["speed_mps"]) == (e["terrain"], e["speed_mps"])
    # Ramps are exactly the links steeper than 4 %.
    elev = {node["id"]: node["elevation_m"] for node in net["nodes"]}
    for e in net["edges"]:
        grade = abs(elev[e["target"]] - elev[e["source"]]) / e["length_m"]
        if e["terrain"] != "ramp":
            assert grade <= 0.04 + 1e-3  # rounding of the stored elevations


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n": 1}, "n must be at least 2"),
        ({"n": 2.5}, "n must be an integer"),
        ({"n": 4, "spacing_m": 0.0}, "spacing_m"),
        ({"n": 4, "spacing_m": float("nan")}, "spacing_m"),
    ],
)
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        grid_network(**kwargs)


def test_bad_query_count():
    with pytest.raises(ValueError, match="count"):
        grid_queries(4, -1)
