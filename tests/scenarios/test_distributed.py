"""Scenario sweeps on a Dask cluster: the same rows as the serial sweep, in the same order."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from scenarios import compute_scenario, iter_combinations, load_scenario, run_scenario
from scenarios.distributed import cluster_plan_fn

from ..dask_support import two_worker_cluster

EXAMPLES = Path(__file__).resolve().parents[2] / "scenarios" / "examples"


def compute_scenario_distributed(scenario, client, progress=False, chunk_size=None):
    combos = iter_combinations(scenario)
    fn = cluster_plan_fn(scenario, client, combos, progress=progress, chunk_size=chunk_size)
    return compute_scenario(scenario, progress=False, plan_fn=fn)


@pytest.fixture(scope="module")
def client():
    with two_worker_cluster() as (c, _cluster):
        yield c


@pytest.mark.parametrize("name", ["farm.toml", "mine_haul.toml"])
@pytest.mark.parametrize("chunk_size", [None, 1, 5])
def test_rows_equal_the_serial_run_row_for_row(client, name, chunk_size):
    scenario = load_scenario(EXAMPLES / name)
    serial = compute_scenario(scenario, progress=False)
    got = compute_scenario_distributed(scenario, client, progress=False, chunk_size=chunk_size)
    assert got.columns == serial.columns
    assert len(got.rows) == len(serial.rows) == scenario.combinations
    for a, b in zip(got.rows, serial.rows, strict=True):
        assert a == b
    assert got.feasible_count == serial.feasible_count


def test_network_axis_sweep_equals_serial(client, tmp_path):
    """charger_power_scale loads one network per value: each is broadcast and used by its
    own combinations."""
    text = (EXAMPLES / "benchmark_grid.toml").read_text()
    text = text.replace("n = 25", "n = 8").replace("count = 10", "count = 4")
    path = tmp_path / "grid.toml"
    path.write_text(text)
    scenario = load_scenario(path)
    serial = compute_scenario(scenario, progress=False)
    got = compute_scenario_distributed(scenario, client, progress=False)
    assert len(serial.networks) == 3
    assert got.rows == serial.rows


def test_run_scenario_with_a_client_writes_the_serial_files(client, tmp_path):
    for name in ("farm.toml", "farm_network.json"):
        shutil.copy(EXAMPLES / name, tmp_path / name)
    serial = run_scenario(tmp_path / "farm.toml", out_dir=tmp_path / "serial", progress=False)
    dist = run_scenario(
        tmp_path / "farm.toml", out_dir=tmp_path / "dask", progress=False, client=client
    )
    assert dist.rows == serial.rows
    for name in ("results.csv", "results.json"):
        assert (tmp_path / "dask" / name).read_bytes() == (tmp_path / "serial" / name).read_bytes()


def test_progress_bar_follows_the_tasks(client, monkeypatch):
    import sys

    import tqdm

    seen = []

    class RecordingBar(tqdm.tqdm):
        def update(self, n=1):
            out = super().update(n)
            seen.append(self.n)
            return out

    scenario = load_scenario(EXAMPLES / "farm.toml")
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)
    monkeypatch.setattr(tqdm, "tqdm", RecordingBar)
    compute_scenario_distributed(scenario, client, progress=True, chunk_size=1)
    # The bar advances once per finished task, never past the total, and ends full
    # (counted on the bar itself: what reaches the terminal depends on tqdm's refresh timer).
    assert len(seen) >= 2
    assert seen == sorted(seen)
    assert seen[0] > 0
    assert seen[-1] == scenario.combinations


def test_each_network_is_loaded_once(client, tmp_path, monkeypatch):
    """The distributed sweep hands the networks it loaded to the table builder, which does
    not load them again (one load per distinct network, three here)."""
    import scenarios.distributed as dist
    import scenarios.sweep as sweep

    text = (EXAMPLES / "benchmark_grid.toml").read_text()
    text = text.replace("n = 25", "n = 8").replace("count = 10", "count = 4")
    path = tmp_path / "grid.toml"
    path.write_text(text)
    serial = compute_scenario(load_scenario(path), progress=False)
    loads = []

    def counting(load):
        def wrapped(source):
            loads.append(source)
            return load(source)

        return wrapped

    monkeypatch.setattr(dist, "load_network", counting(dist.load_network))
    monkeypatch.setattr(sweep, "load_network", counting(sweep.load_network))
    got = run_scenario(path, out_dir=tmp_path / "out", progress=False, client=client)
    assert got.rows == serial.rows
    assert len(loads) == len(serial.networks) == 3


def _with_unknown_via(tmp_path):
    """farm.toml with a via stop that is not a node: found only when the query is planned."""
    for name in ("farm.toml", "farm_network.json"):
        shutil.copy(EXAMPLES / name, tmp_path / name)
    path = tmp_path / "farm.toml"
    text = path.read_text()
    bad = 'destination = "far_paddock"\nvia = ["nowhere"]'
    assert text.count('destination = "far_paddock"') == 1
    path.write_text(text.replace('destination = "far_paddock"', bad))
    return path


@pytest.mark.parametrize("chunk_size", [None, 1])
def test_a_combination_that_fails_to_plan_raises_the_serial_error(client, tmp_path, chunk_size):
    from scenarios import ScenarioError

    scenario = load_scenario(_with_unknown_via(tmp_path))
    with pytest.raises(ScenarioError) as serial:
        compute_scenario(scenario, progress=False)
    with pytest.raises(ScenarioError) as dist:
        compute_scenario_distributed(scenario, client, progress=False, chunk_size=chunk_size)
    assert str(dist.value) == str(serial.value)
    assert "via[0]" in str(serial.value) and "nowhere" in str(serial.value)
    assert "farm.toml:" in str(serial.value)  # located at the query's line
